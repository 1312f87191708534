"""Readers and writers at the edges: CAN frames (python-can + cantools) and MDF4."""
