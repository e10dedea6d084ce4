"""The presets that ship with wiggle, installed as ``wiggle.profiles``.

Parameter sets (``*.toml`` here), reference sets (``references/``) and example sessions
(``examples/``). Read them by name through :mod:`wiggle.files.presets`, not by path: in an
installed copy they live inside the package.
"""
