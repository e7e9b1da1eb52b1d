"""svkit's bundled data as a package (``svkit_data``), so that an installed svkit finds the demo scene
(``importlib.resources.files("svkit_data") / "scenes" / "demo.toml"``). Only the demo's meshes are
packaged; the other meshes here are the test suite's. Sources and licences: SOURCES.md."""
