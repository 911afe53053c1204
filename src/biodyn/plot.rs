//! SVG plots of measured vs fitted responses (magnitude and phase over frequency).
