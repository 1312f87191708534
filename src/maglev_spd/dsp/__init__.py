"""Signal-processing building blocks shared by the long- and short-stator systems."""
