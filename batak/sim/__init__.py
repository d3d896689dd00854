"""Simulated subjects: a pure model of a person doing the Seq, RxnS and RxnM tests.

No I/O beyond reading a subject file, no clock, no threads: every random draw comes
from a ``numpy.random.Generator`` the caller passes in, so a seed reproduces a study.
Times are seconds, lengths metres, positions 3-D points in the subject's shoulder
frame (origin at the shoulder joint O).

Modules: ``subject_file`` (parameters), ``reaction`` (ex-Gaussian, Hick-Hyman),
``reaching`` (minimum-jerk paths, Fitts' law, sphere entry), ``learning`` (practice,
transfer, fatigue, trial noise), ``behaviour`` (``SimulatedSubject``), ``power``.
"""

from batak.sim.behaviour import Movement, Response, SimulatedSubject
from batak.sim.subject_file import SubjectParams, load_subject, load_subjects

__all__ = [
    "Movement",
    "Response",
    "SimulatedSubject",
    "SubjectParams",
    "load_subject",
    "load_subjects",
]
