"""Developer tools (``python -m lerobot_blindfold.tools.check_layers``)."""
