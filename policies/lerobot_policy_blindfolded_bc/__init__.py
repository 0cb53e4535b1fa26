"""LeRobot discovers this distribution by name and imports it: register the core's `blindfolded_bc` policy."""

import lerobot_blindfold.policies  # noqa: F401  (registers config, modeling, processor and lr schedule)
from lerobot_blindfold import lerobot_patches

lerobot_patches.apply()  # this package's LeRobot patches, in one place (see lerobot_patches)
