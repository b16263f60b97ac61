"""What goes over the wire: topic names and QoS, sample stamps, the raw CDR codec.

ROS-free except :func:`cglp_ros.wire.topics.data_qos`, which builds an rclpy
QoS profile when called.
"""
