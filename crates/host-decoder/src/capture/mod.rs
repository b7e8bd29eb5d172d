//! Reading and writing camera captures (MCAP, frame folders) as borrowed frames.
