"""Moved to :mod:`lstdmu.interaction.evaluation`; this alias goes in the next release."""

from lstdmu._moved import moved

moved(__name__, "lstdmu.interaction.evaluation")
