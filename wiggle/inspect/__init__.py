"""``wiggle inspect``: a summary of any file wiggle reads or writes, as plain data.

May import every room below it (``method``, ``files``, ``study``, ``export``), never the workflows
on top (``recorder``, ``batch``) and never ``plots`` or ``viewer``.
"""
