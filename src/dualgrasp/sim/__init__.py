"""The simulated dual-arm world: pybullet, two Pandas, two RGB-D cameras, part-labelled objects."""
