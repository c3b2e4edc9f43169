//! The two-arm pot-lift environment (filled in by the scene work).
