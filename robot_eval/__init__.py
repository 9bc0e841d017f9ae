"""robot_eval."""
