//! The adaptive linear octree: Morton keys and the on-disk store that ingest writes and the
//! solver and extractor read through memory maps.
//!
//! This module owns the store's file layout (see `store`); it does not decide which points go
//! in (that is `ingest`) nor what is computed over the nodes (that is `poisson`).

pub mod build;
pub mod flush;
pub mod key;
pub mod leaf;
pub mod record;
pub(crate) mod store;
pub(crate) mod writer;

pub use flush::SyncPolicy;
pub use key::{NodeKey, MAX_DEPTH};
pub use record::MAX_BUILD_DEPTH;
pub use store::{NodeRecord, OctreeStore, StoreHeader};
