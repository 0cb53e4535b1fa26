"""LeRobot discovers this distribution by name and imports it: register the core's `blindfolded_bc` policy."""
