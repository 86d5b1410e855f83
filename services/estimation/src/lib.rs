//! Freespace estimation, `algorithms.md` sections 5, 6, 8 and 9.
