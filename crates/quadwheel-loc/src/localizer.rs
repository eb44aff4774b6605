//! The top-level localizer (placeholder; filled in below).
