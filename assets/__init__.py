"""MJCF assets of the crossing scene, shipped inside the installed package as ``pedmujoco.assets``."""
