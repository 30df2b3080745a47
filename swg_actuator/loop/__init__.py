"""Real-time loop logic without ROS: step pacing, catch-up, slips and command supervision."""
