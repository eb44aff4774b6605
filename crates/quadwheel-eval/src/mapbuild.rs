//! mapbuild (in progress)
