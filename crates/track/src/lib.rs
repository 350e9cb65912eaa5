//! Track geometry.
#![warn(missing_docs)]
