"""Cameras, rigid transforms, multi-view fusion and object proposals."""
