//! VTU writer (todo).
