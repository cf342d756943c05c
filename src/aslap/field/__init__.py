"""Field missions: a model learned once, a live session fed GPS-tagged readings, and the
files a ground station opens."""
