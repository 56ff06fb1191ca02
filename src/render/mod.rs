//! The CPU reference renderer (both modes) and the image metrics every other renderer is judged by.
