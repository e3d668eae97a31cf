"""Moved to :mod:`lstdmu.policies.nonparametric`; this alias goes in the next release."""

from lstdmu._moved import moved

moved(__name__, "lstdmu.policies.nonparametric")
