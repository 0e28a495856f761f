"""Offline tools: in-process closed loop, open-loop simulation, comparison, campaigns."""
