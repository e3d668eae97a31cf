"""Moved to :mod:`lstdmu.td.exact`; this alias goes in the next release."""

from lstdmu._moved import moved

moved(__name__, "lstdmu.td.exact")
