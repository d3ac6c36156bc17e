"""Quintic trajectories, candidate search, clearance check and the transport planner node."""
