"""ev3drive stage: model."""
