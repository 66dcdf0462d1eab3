"""The studio: a browser workbench over the whole pipeline (architecture.md, "The studio").

`fit.studio.session` keeps the work on disk (no viser); `fit.studio.app` is the page
(viser, the `[studio]` extra).
"""
