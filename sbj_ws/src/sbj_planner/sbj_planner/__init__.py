"""Lookup tables, deviation detection and the juggling commander of the SBJ."""
