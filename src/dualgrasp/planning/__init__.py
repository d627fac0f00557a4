"""From reasoner answers to grasps: regions, filtering, parallel/coordinated choice, refinement."""
