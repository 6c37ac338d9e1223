"""LeRobotDataset I/O with the HINT columns; synthetic data for smoke tests."""
