"""The closed loop the heads exist for (paper Section 4, Appendix D): the streaming clock and protocols, and the
heads riding inside pi05's action forward."""
