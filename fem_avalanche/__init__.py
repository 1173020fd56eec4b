"""fem_avalanche: finite elements for the partial-fluidization model of granular avalanches."""
__version__ = "0.1.0"
