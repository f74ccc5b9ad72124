"""Obstacles and traffic: the obstacle layer (Frenet planner reference, convex region) and
the collision / region control barrier functions as affine rows."""
