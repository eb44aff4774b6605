//! quadwheel-robot
