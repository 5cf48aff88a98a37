"""Identification from bench logs: a leg drive's (excitation, fit, log I/O, report)
and the platform's geometry (``calibration``)."""
