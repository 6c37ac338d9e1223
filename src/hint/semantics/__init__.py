"""What & where: task manager, VLM clients, grounders, trackers and output parsing."""
