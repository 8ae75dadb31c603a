"""Obstacle avoidance: the 1 cm workspace graph and its searches (:mod:`.graph`), whole-robot collision checks
(:mod:`.collision`), manual and automatic avoidance with re-planning (:mod:`.avoid`).
"""
