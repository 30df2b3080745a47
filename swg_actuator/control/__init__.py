"""Controller law and setpoint signal generators shared by nodes and batch runs."""
