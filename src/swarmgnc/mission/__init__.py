"""Missions: the scenario schema, tasks, allocation and metrics."""
