"""7x7 Mamdani fuzzy PI position controller (paper Table 1) with KI/KP/KU scaling, MATLAB .fis exchange, and its ROS 2 node."""
