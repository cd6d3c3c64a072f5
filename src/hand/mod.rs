//! Hand models: URDF and MJCF loaders into one kinematic tree, forward kinematics,
//! point Jacobians, collision geometry, contact candidates and self-collision pairs.
