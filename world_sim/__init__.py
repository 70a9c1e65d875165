"""camnet world model: kinematics, environment, sensors, and the world-sim process."""
