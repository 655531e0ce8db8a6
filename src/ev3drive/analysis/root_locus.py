"""Deprecated: the root locus moved to :mod:`ev3drive.analysis.locus` (a module is not named
like the function it holds)."""

from ev3drive._deprecated import moved_module

moved_module(__name__, "ev3drive.analysis.locus")
