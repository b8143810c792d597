"""bevnav: robot navigation from 3D point clouds in bird's-eye view."""
__version__ = "0.1.0"
