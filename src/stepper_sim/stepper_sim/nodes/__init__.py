"""The simulator's ROS 2 nodes: motor_plant, bag_recorder, bag_player."""
