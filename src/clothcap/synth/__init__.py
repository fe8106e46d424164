"""The synthetic studio: simulated garments, camera rigs and rendered captures."""
