"""The operator's screen and keys (pygame), shared by the human experts, the teleoperators and the robot wrapper."""
