//! Freespace user input (head-movement sensor), `algorithms.md` section 7.
