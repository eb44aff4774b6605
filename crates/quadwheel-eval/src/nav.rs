//! nav (in progress)
