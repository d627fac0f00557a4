"""File formats: scene directories, images, PLY, atomic output."""
