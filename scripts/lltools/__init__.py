"""Tooling shared by scripts/reproduce, scripts/report and scripts/bench: the offline loop,
the metrics, the table and the plots. Not a ROS package; it imports the packages' cores."""
