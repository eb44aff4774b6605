//! quadwheel-loc
