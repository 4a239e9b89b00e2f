"""The robot: actuator setpoints at the controller rate, limits and time scaling."""
