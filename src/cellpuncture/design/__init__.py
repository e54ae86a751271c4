"""Mechanism design (ch. 2): the beam-frame solver so far; the amplifier's models are to come."""
