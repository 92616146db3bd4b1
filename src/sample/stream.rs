//! Seeded, chunked, parallel sample generation: any `PointSampler` plus `Noise` becomes a
//! stream of `PointChunk`s of `SAMPLE_CHUNK` points.
//!
//! Chunk `k` is drawn from its own generator `Rng::for_stream(seed, k)`, so the cloud depends
//! only on (sampler, count, seed, noise) and never on the number of threads or the order in
//! which chunks are computed. Chunks are computed a few at a time in parallel and handed out in
//! order, so memory stays bounded whatever the count.

use rayon::prelude::*;

use crate::core::PointChunk;
use crate::error::Result;
use crate::sample::noise::Noise;
use crate::sample::rng::Rng;
use crate::sample::surface::PointSampler;

/// Points per generated chunk (the unit of determinism and of parallel work).
pub const SAMPLE_CHUNK: usize = 1 << 16;

/// Chunks computed in parallel before they are handed out (bounds memory to about
/// `BATCH_CHUNKS * SAMPLE_CHUNK * 48` bytes).
const BATCH_CHUNKS: u64 = 8;

/// What to draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleOptions {
    /// Number of points.
    pub count: u64,
    /// Seed of the whole cloud.
    pub seed: u64,
    /// Perturbations (none by default).
    pub noise: Noise,
}

impl Default for SampleOptions {
    fn default() -> Self {
        SampleOptions {
            count: 100_000,
            seed: 0,
            noise: Noise::NONE,
        }
    }
}

impl SampleOptions {
    /// Number of chunks the cloud is drawn in.
    pub fn chunk_count(&self) -> u64 {
        self.count.div_ceil(SAMPLE_CHUNK as u64)
    }
}

/// Chunk `index` of the cloud described by `options` (positions and normals).
pub fn sample_chunk(sampler: &dyn PointSampler, options: &SampleOptions, index: u64) -> PointChunk {
    let start = index.saturating_mul(SAMPLE_CHUNK as u64);
    let len = options.count.saturating_sub(start).min(SAMPLE_CHUNK as u64) as usize;
    let mut chunk = PointChunk::default();
    chunk.positions.reserve(len);
    chunk.normals.reserve(len);
    let mut rng = Rng::for_stream(options.seed, index);
    sampler.sample_into(len, &mut rng, &mut chunk);
    options.noise.apply(&mut chunk, &mut rng, &sampler.bounds());
    chunk
}

/// Draws the whole cloud and hands it to `emit` chunk by chunk, in order. Returns the number
/// of points emitted.
///
/// # Errors
/// `Error::InvalidArgument` for unusable noise amounts; any error `emit` returns (which stops
/// the stream).
pub fn stream_samples(
    sampler: &dyn PointSampler,
    options: &SampleOptions,
    emit: &mut dyn FnMut(&PointChunk) -> Result<()>,
) -> Result<u64> {
    options.noise.validate()?;
    let chunks = options.chunk_count();
    let mut emitted = 0u64;
    let mut first = 0u64;
    while first < chunks {
        let last = (first + BATCH_CHUNKS).min(chunks);
        let batch: Vec<PointChunk> = (first..last)
            .into_par_iter()
            .map(|k| sample_chunk(sampler, options, k))
            .collect();
        for chunk in &batch {
            emit(chunk)?;
            emitted += chunk.len() as u64;
        }
        first = last;
    }
    Ok(emitted)
}

/// The whole cloud in memory (for tests and small clouds).
///
/// # Errors
/// As `stream_samples`.
pub fn sample_points(sampler: &dyn PointSampler, options: &SampleOptions) -> Result<PointChunk> {
    let mut all = PointChunk::default();
    stream_samples(sampler, options, &mut |chunk| {
        all.extend_from(chunk);
        Ok(())
    })?;
    Ok(all)
}
