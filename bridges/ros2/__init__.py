"""The ROS 2 bridge over rmw_zenoh's wire format (docs/ros2.md): `rmw_zenoh.py` spells the keys,
liveliness tokens, QoS strings, attachments and GIDs of rmw_zenoh's design document;
`messages.py` maps gazelab's messages onto standard ROS 2 message types, serialised as CDR by
rosbags; `bridge.py` is the process (`gazelab bridge ros2`)."""
