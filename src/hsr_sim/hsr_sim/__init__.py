"""MuJoCo simulated Toyota HSR grasping in clutter."""
