"""Shared ROS plumbing of the trussbot nodes: topic names, QoS profiles, executors, CPU policy,
parameter declaration, the node ``main`` wrapper, stamp conversion and the package data lookup.

Importing the package imports nothing else: ``topics``, ``cpu_policy``, ``stamps`` and ``data``
are pure (no rclpy), so pure code may use them.
"""
