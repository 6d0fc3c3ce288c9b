"""Names of the labelling step that the command line needs without loading OpenCV (the
``sanav label`` parser is built for every command, ``sanav --help`` included)."""

TRACKERS = ("csrt", "kcf", "mil")
"""OpenCV contrib trackers ``sanav label --tracker`` can follow the robot with."""

LABEL_FILE = "label.json"
"""The file a label set describes itself in (inside ``sanav label --out``)."""
