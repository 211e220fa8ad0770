"""rosbag2 MCAP bags: writer, reader, repair."""
