"""Moved to :mod:`lstdmu.policies.serialize`; this alias goes in the next release."""

from lstdmu._moved import moved

moved(__name__, "lstdmu.policies.serialize")
