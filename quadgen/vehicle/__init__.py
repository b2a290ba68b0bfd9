"""Your vehicle, end to end (``quadgen vehicle``): from a flight log of a vehicle quadgen was never told
about to the files that fly it (docs/vehicle.md)."""
