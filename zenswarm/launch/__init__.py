"""The launcher's process supervision (the services' own lifecycle is `zenswarm.lifecycle`)."""
