"""Moved to :mod:`lstdmu.experiments.sweep`; this alias goes in the next release."""
from lstdmu._moved import moved

moved(__name__, "lstdmu.experiments.sweep")
