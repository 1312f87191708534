"""Live operation: block pipeline over CAN frames, result frames, web display."""
