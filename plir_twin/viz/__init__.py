"""Off-screen video and contact sheets (:mod:`.render`; it picks the OpenGL backend, so nothing here imports
MuJoCo at import time) and figures (:mod:`.plots`).
"""
