"""Learners shared by the devices: radial-basis-function networks."""
