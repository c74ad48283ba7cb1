"""MuJoCo scenes, rendering and segmentation. Imports MuJoCo and robosuite: load only where needed."""
