"""ROS 2 on rmw_zenoh's wire, without a ROS install: names and keys, CDR, attachments, a node.

`names` (pure: keys, tokens, type hashes, GIDs), `cdr` (JointState and Float64MultiArray via
rosbags), `attachment` (rmw_zenoh's per-sample attachment), `node` (the Zenoh session that
joins a ROS 2 graph). docs/real-robots.md says how to point it at an arm.
"""
