"""``pap annotate``: the annotation web app (server in :mod:`.server`, pages in ``static/``).

:mod:`.sphere` segments annotator prompts in gaze views; :mod:`.store` keeps the
dataset folder and every item's state; :mod:`.drafts` the working masks;
:mod:`.tiles` the tile pyramids the browser zooms through; :mod:`.fill` a
model-free stand-in segmenter.
"""
