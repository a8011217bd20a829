"""Built-in example scenarios (TOML files shipped with the package).

The names live here, with no imports, so that the command line can list them without loading the
scenario machinery.
"""

__all__ = ["EXAMPLES"]

#: The built-in examples, ``pixelpath sim --example NAME``.
EXAMPLES = (
    "circle",
    "ellipse",
    "figure8",
    "waypoints",
    "demo",
    "fleet",
    "swap",
    "crossing",
    "corridor",
)
