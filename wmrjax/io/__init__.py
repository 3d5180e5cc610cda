"""Input and output: robot logs (CSV, ROS bags), scenario files and gain export."""
