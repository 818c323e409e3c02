"""Command-line commands, one module per stage; each exposes ``register(app)``.

Keep each command a few lines that call the library; shared helpers live in ``_common``.
"""
