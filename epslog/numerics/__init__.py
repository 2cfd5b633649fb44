"""Numerical helpers shared by the stages: order statistics (:mod:`.stats`) and the fitters (:mod:`.fit`)."""
