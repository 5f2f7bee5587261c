"""The order of the tutorials in the gallery: by their number (``plot_10`` after ``plot_9``)."""

import re


class TutorialNumber:
    """Sort key of sphinx-gallery's ``within_subsection_order``: ``plot_N_...`` by ``N``."""

    def __init__(self, src_dir):
        self.src_dir = src_dir

    def __call__(self, filename):
        match = re.match(r"plot_(\d+)_", filename)
        return (int(match.group(1)) if match else 10**9, filename)

    def __repr__(self):
        return "<TutorialNumber>"
