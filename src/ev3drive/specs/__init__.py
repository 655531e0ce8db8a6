"""ev3drive stage ``specs``: the handout's three specifications and their one judge.

:mod:`ev3drive.specs.judge` defines each spec once, for the linear sampled-data loop and for the
detailed robot; ``design``, ``verify``, the studio, the workshop and the report all ask it.
"""
