"""The brick in the loop: the SSH link to an EV3 running ev3dev (:mod:`~ev3drive.brick.link`),
the lab's runs on it (:mod:`~ev3drive.brick.runs`), and a stand-in brick for tests
(:mod:`~ev3drive.brick.standin`)."""
