//! quadwheel-nav
