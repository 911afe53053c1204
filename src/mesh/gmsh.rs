//! Gmsh MSH reader and writer (todo).
