"""Hardware-in-the-loop: RobotBase over MAVLink, and the simulator served as a MAVLink vehicle."""
