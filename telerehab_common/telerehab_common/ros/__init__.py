"""The ROS 2 helpers of telerehab_common (rclpy): parameter declaration with descriptors
(``ros_params``), the graph's QoS profiles (``qos``), endpoints and a node's core host
(``endpoints``), the executors (``executor``), a node's main (``node_main``), how a node
ends (``node_exit``: NodeExit) and the graph guard (``graph_guard``). Everything else in
telerehab_common is ROS-free."""
