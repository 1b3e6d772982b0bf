//! zero_copy
