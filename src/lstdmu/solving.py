"""Moved to :mod:`lstdmu.irl.solving`; this alias goes in the next release."""

from lstdmu._moved import moved

moved(__name__, "lstdmu.irl.solving")
