"""Studies on solved laps: setup optimisation (more move here with the layout change)."""
