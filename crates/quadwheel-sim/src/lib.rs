//! quadwheel-sim
