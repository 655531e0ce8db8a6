"""ev3drive stage: analysis."""
