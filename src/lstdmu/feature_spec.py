"""Moved to :mod:`lstdmu.features.spec`; this alias goes in the next release."""

from lstdmu._moved import moved

moved(__name__, "lstdmu.features.spec")
