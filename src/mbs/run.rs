//! Runs a model file's analyses.
