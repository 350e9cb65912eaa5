//! Vehicle models.
#![warn(missing_docs)]
