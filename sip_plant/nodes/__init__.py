"""ROS 2 nodes of the plant: the simulated plant (``plant_sim``)."""
