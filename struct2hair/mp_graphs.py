"""mediapipe graphs (TFLite models shipped inside the ``mediapipe`` wheel), built once.

Graphs: ``face_mesh`` (468-point face mesh, up to 4 faces), ``selfie_segmentation``
(the person), ``face_detection_short`` and ``face_detection_full`` (BlazeFace, short
and full range).  Nothing is downloaded: the models come with mediapipe 0.10.14.
"""

from __future__ import annotations

import threading
import warnings

import numpy as np

__all__ = ["GraphCache", "GRAPHS", "quiet_mediapipe"]


def quiet_mediapipe():
    import os

    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    import mediapipe as mp

    return mp


class GraphCache:
    """mediapipe graphs built once per process and reused.

    Building a graph loads its TFLite model (about half a second of CPU, more on a
    loaded machine); with ``static_image_mode`` every ``process`` call is
    independent of the previous one, so one graph serves every portrait.  A graph is
    not safe to run from two threads at once: each has its own lock, held while it
    runs (the service's worker threads share them); a forked process builds its own.
    """

    def __init__(self):
        import os

        self._lock = threading.Lock()
        self._graphs: dict[str, tuple[object, threading.Lock]] = {}
        self._pid = os.getpid()

    def get(self, name: str):
        import os

        with self._lock:
            if os.getpid() != self._pid:
                # A forked child: the parent's graphs' threads did not come along.
                self._graphs, self._pid = {}, os.getpid()
            if name not in self._graphs:
                self._graphs[name] = (self._build(name), threading.Lock())
            return self._graphs[name]

    @staticmethod
    def _build(name: str):
        mp = quiet_mediapipe()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if name == "face_mesh":
                return mp.solutions.face_mesh.FaceMesh(
                    static_image_mode=True, max_num_faces=4, refine_landmarks=False,
                    min_detection_confidence=0.5)
            if name == "selfie_segmentation":
                return mp.solutions.selfie_segmentation.SelfieSegmentation(model_selection=0)
            if name in ("face_detection_short", "face_detection_full"):
                # BlazeFace: short range (faces within ~2 m) and full range (~5 m).
                return mp.solutions.face_detection.FaceDetection(
                    model_selection=0 if name.endswith("short") else 1,
                    min_detection_confidence=0.5)
            raise KeyError(f"unknown mediapipe graph {name!r}")

    def process(self, name: str, img: np.ndarray):
        graph, lock = self.get(name)
        with lock, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return graph.process(np.ascontiguousarray(img))


GRAPHS = GraphCache()
