"""The simulated Marlin printer: firmware, link and machine models, pty and sim:// URLs."""
