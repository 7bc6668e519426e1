"""Scenario sets with the papers' distribution (and real-shaped ones), cached as datasets."""
