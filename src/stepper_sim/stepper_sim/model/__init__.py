"""The plant model: motor (1), H-bridges, sensors and load."""
