"""shoepose: 6-DoF pose of every instance of a known object class in RGB-D images."""

__version__ = "0.1.0"
