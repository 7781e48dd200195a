"""Planning on the robot-centric field grid: the structured prior, plan relaxation, depth fields and the depth guard, and the plan geometry. No network runs here."""
