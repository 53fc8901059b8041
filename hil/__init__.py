"""Hardware-in-the-loop: scenario replay on the C core (SIL) or a Crazyflie (cflib)."""
