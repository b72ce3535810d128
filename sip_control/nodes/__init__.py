"""ROS 2 nodes of the controllers and the supervisor (thin shells over the pure cores)."""
