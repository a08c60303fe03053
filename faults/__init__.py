"""Fault models: network, robot faults, disturbance and byzantine robots, schedules."""
