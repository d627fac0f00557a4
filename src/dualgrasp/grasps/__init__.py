"""Grasp candidates: the GraspSet type, the Panda hand model, the built-in generator."""
