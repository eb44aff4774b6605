//! quadwheel-rl
