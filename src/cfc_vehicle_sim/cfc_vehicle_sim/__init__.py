"""One dynamics node per vehicle: the front-steered (tricycle) vehicle model."""
