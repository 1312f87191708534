"""Long-stator (high-speed maglev) positioning: sensor physics simulation and switching."""
