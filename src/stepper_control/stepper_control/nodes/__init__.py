"""The controllers' ROS 2 nodes: speed_filter, position_controller, current_controller."""
