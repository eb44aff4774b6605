//! localization (in progress)
