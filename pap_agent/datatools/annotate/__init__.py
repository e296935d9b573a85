"""``pap annotate``: the annotation web app (server in `server`, pages in ``static/``).

`sphere` segments annotator prompts in gaze views; `store` keeps the
dataset folder and every item's state; `drafts` the working masks;
`tiles` the tile pyramids the browser zooms through; `fill` a
model-free stand-in segmenter.
"""
