//! End-to-end tests of the `irbeacon` binary and the libraries, one module per topic.

mod codebook;
mod util;
