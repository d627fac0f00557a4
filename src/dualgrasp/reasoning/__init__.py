"""The reasoner: arm allocation (step 1) and grasp-region selection on gridded crops (step 2)."""
