"""Training only (never on the robot): datasets in the GNM trajectory format, the training loop, distributed data parallel and warm starts."""
