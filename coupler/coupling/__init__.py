"""Coupling: the participant interface every engine implements and the solid map between them."""
