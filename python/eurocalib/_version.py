"""The package version, in a leaf module so that any layer can name it without importing the
package's __init__ (which imports the io layer)."""

__version__ = "0.1.0"
