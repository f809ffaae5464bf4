"""Figures: the single wheel's (Figs. 7, 8, J), the robot's climb (snapshots, animation), the
stairs comparison (Figs. 13, 15, heat maps) and plots of a bus log or trace."""
