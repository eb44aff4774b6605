//! locomotion (in progress)
