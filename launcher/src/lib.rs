//! The `freespace` launcher: starts, supervises, restarts and swaps the services of a run.

pub mod supervisor;
