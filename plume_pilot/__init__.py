"""plume-pilot: moth-inspired odour-source localisation for drones (Liberzon et al. 2018)."""

__version__ = "0.1.0"
