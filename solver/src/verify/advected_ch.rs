//! Advected Cahn–Hilliard verification (placeholder module filled in below).
