"""What is being controlled: 1-DOF robot, contact environments, hand, sensor, pinocchio arm."""
