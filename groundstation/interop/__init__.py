"""Outside tools: Foxglove (live and schemas), ROS 2 bridge, Zenoh access control."""
