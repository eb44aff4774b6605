//! quadwheel-tasks
