"""The paper's data tools: building a PAP-12K-style dataset of your own.

Three steps, three commands (``pap dataset qa``, ``pap annotate``, ``pap dataset stats``):

- `qa`: the question-generation agent (appendix, Phase 1). A VLM sees the
  panorama and its six cube faces and proposes objects with 2-4 affordance
  questions each; several models' proposals are merged into a review queue.
- `annotate`: the annotation web app (Phase 2 and the review rounds).
  Clicks on the panorama are segmented in an undistorted gaze view and
  back-projected onto the ERP; saves write the PAP-12K released layout.
- `stats`: the dataset statistics figure and table.
"""
