"""Building and locating FMUs."""
