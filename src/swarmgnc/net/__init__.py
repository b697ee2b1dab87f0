"""swarmgnc on the wire: ROS 2 messages and rmw_zenoh's key expressions, liveliness tokens and attachments,
so that ROS 2 nodes running rmw_zenoh see swarmgnc's topics (docs/network.md)."""
