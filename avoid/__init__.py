"""hitme stage ``avoid``: the decision algorithm of paper §2 and the comparison of Tables 1–3.

The robot sits at the origin of the paper frame P (x right, y forward, z up, metres); the
tracker hands over the ball's position and velocity, and a decision method returns the unit
direction the robot should move:

- :mod:`avoid.trigger` — when to decide (§2: four measurements, sphere of radius r within t);
- :mod:`avoid.decisions.optimal` — the 'optimal' method (§2.1), exact and gradient descent;
- :mod:`avoid.decisions.parallelepiped` — the parallelepipedic robot method (§2.2);
- :mod:`avoid.trajectories` — the throw distribution of the comparison, and state checks;
- :mod:`avoid.compare` — Tables 1–3; :mod:`avoid.plot` — Figure 3.
"""
