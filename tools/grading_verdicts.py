"""The marks of Assignment 2, with the mistake each wrong answer shows (the grader's side only).

Used by tools/grade.py, outside the student's kernel, on the answers recorded during grading. The
expected values are computed here from the data of the assignment's key (solutions/assignment2/
key.py) with course_lib.camera; neither this file nor the key reaches students. A verdict names what
is wrong (the unit, the sign, an axis, K transposed, R applied as R^T, the formula applied once,
"rounded too early") and never the expected value, so it can go into the feedback as it is. The share
of the marks a named mistake earns is the key's PARTIAL_CREDIT policy.
"""
from __future__ import annotations

import importlib.util
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from course_lib import camera
from course_lib.checks_assignment2 import AUTO_PARTS, MARKS, PART_ANSWERS, Missing, Unreadable

OK_MARK, BAD_MARK = "✓", "✗"
ACCEPT_VALUES = ("either", "exact", "once")
CONVENTIONS = {
    "exact": "the exact inverse of the distortion model (the coefficients map ideal -> observed, as "
             "calibration tools estimate them)",
    "once": "the formula applied once to the observed normalized point (the coefficients read as a "
            "correction observed -> ideal)",
}


@dataclass
class Judgement:
    """One answer judged: `score` in [0, 1], the `message`, and the named `mistake` ("" if right)."""

    score: float
    message: str
    mistake: str = ""

    @property
    def ok(self) -> bool:
        return self.score >= 1.0


def load_key(source_dir: Path):
    """The key module of an assignment (its key.py in the course's source folder)."""
    path = Path(source_dir) / "key.py"
    if not path.exists():
        raise SystemExit(f"grade.py: {path} is missing: the assignment's key and partial-credit policy")
    spec = importlib.util.spec_from_file_location(f"_key_{abs(hash(str(path)))}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def as_numbers(given: Any, shape: tuple):
    """`given` as a float array of `shape`, or (None, why not)."""
    n = int(np.prod(shape))
    if isinstance(given, Missing):
        return None, f"`{given.name}` is not defined (was its answer cell run?)"
    if isinstance(given, Unreadable):
        return None, f"the answer is a {given.type_name}, not a number or an array"
    if given is Ellipsis:
        return None, "not answered (still ...)"
    if given is None:
        return None, "the answer is None"
    if isinstance(given, (str, bytes)):
        return None, "the answer is a text, not a number"
    try:
        arr = np.asarray(given, dtype=float)
    except (TypeError, ValueError):
        return None, f"the answer is a {type(given).__name__}, not a number or an array"
    if arr.size != n:
        what = "one number" if n == 1 else f"{n} numbers (shape {shape})"
        return None, f"expected {what}, the answer has {arr.size} (shape {arr.shape})"
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        return None, "the answer contains NaN or inf"
    return arr, None


def _err(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))


def _matches(arr, value, tol: float) -> bool:
    if value is None:
        return False
    v = np.asarray(value, dtype=float)
    return v.size == arr.size and bool(np.all(np.isfinite(v))) and _err(arr, v.reshape(arr.shape)) <= tol


def round_sig(x: float, n: int) -> float:
    """`x` rounded to `n` significant digits."""
    if x == 0 or not math.isfinite(x):
        return x
    return round(x, n - 1 - int(math.floor(math.log10(abs(x)))))


def is_rounding_of(arr, ref, tol: float) -> bool:
    """True when every entry of `arr` is the entry of `ref` (within `tol`) or that entry rounded to two or
    more significant digits (exactly, up to float noise): "rounded too early", not a band around it."""
    arr, ref = np.ravel(np.asarray(arr, float)), np.ravel(np.asarray(ref, float))
    if arr.size != ref.size:
        return False
    for a, r in zip(arr, ref):
        if abs(a - r) <= tol:
            continue
        if not any(abs(a - round_sig(r, n)) <= 1e-9 * max(1.0, abs(r)) for n in range(2, 9)):
            return False
    return True


def _factor(arr, ref, unit: str) -> tuple[str, str]:
    """(mistake name, hint) for a sign, a power of ten, swapped or negated components; ("", "") if none."""
    ref = np.asarray(ref, float)
    tol = 1e-3 * max(1e-12, float(np.max(np.abs(ref))))
    if _matches(arr, -ref, tol):
        return "sign", "the sign is wrong."
    if arr.size > 1:
        bad = [i for i in range(arr.size) if abs(arr.flat[i] + ref.flat[i]) <= tol < abs(ref.flat[i])]
        good = [i for i in range(arr.size) if abs(arr.flat[i] - ref.flat[i]) <= tol]
        if bad and len(bad) + len(good) == arr.size:
            names = ", ".join(_component(i, arr.size) for i in bad)
            return "sign of a component", f"the sign of {names} is wrong (the other components are right)."
        if arr.size in (2, 3) and _matches(arr, ref[::-1] if arr.size == 2 else ref[[1, 0, 2]], tol):
            return "swapped components", "the first two components are swapped."
    nz = np.abs(ref) > 1e-12
    if np.any(nz):
        ratio = arr[nz] / ref[nz]
        if np.allclose(ratio, ratio.flat[0], rtol=1e-3) and ratio.flat[0] > 0:
            k = math.log10(ratio.flat[0])
            if abs(k - round(k)) < 1e-3 and round(k) != 0:
                k = int(round(k))
                text = f"your answer is {10 ** abs(k):g} times too {'large' if k > 0 else 'small'}"
                if unit == "m" and abs(k) in (2, 3):
                    return "units", text + f": check the units ({'millimetres' if abs(k) == 3 else 'centimetres'} " \
                                           "against metres)."
                return "power of ten", text + "."
    return "", ""


def _component(i: int, n: int) -> str:
    return ("u", "v")[i] if n == 2 else ("X", "Y", "Z")[i] if n == 3 else f"entry {i + 1}"


class Judge:
    """Judges answers against references with the key's tolerances and partial-credit policy."""

    def __init__(self, key):
        self.key = key
        self.policy = dict(getattr(key, "PARTIAL_CREDIT", {}))

    def share(self, table: str, mistake: str) -> float:
        return float(self.policy.get(table, {}).get(mistake, 0.0))

    def judge(self, name: str, table: str, given: Any, refs, *, shape: tuple, unit: str, mistakes=(),
              rounded=(), fallback: str = "", extra_hint=None) -> Judgement:
        """Full marks within the tolerance of one of `refs` = [(value, note)]; else a named mistake from
        `mistakes` = [(value, name, hint)], "rounded too early" (of a ref, or one of `rounded`), a sign or
        a unit, or no marks with `fallback`. The share of a named mistake is the policy's."""
        tol = self.key.TOLERANCES[unit]
        arr, why = as_numbers(given, shape)
        if arr is None:
            return Judgement(0.0, f"{BAD_MARK} {name}: {why}: no marks.", "unreadable")
        refs = [(np.asarray(v, float).reshape(shape), note) for v, note in refs if v is not None]
        for value, note in refs:
            if _err(arr, value) <= tol:
                return Judgement(1.0, f"{OK_MARK} {name}: correct (within {tol:g} {unit}){note}.")
        for value, mistake, hint in mistakes:
            if value is not None and _matches(arr, value, max(tol, 1e-9)) and all(
                    _err(np.asarray(value, float).reshape(shape), r) > tol for r, _ in refs):
                return self._named(name, table, mistake, hint)
        if any(is_rounding_of(arr, r, tol) for r, _ in refs) or any(_matches(arr, v, tol) for v in rounded):
            return self._named(name, table, "rounded too early",
                               "right method, but rounded too early: keep all digits until the end "
                               f"(full marks need {tol:g} {unit}).")
        mistake, hint = _factor(arr, refs[0][0], unit)
        if mistake:
            return self._named(name, table, mistake, hint)
        tip = (extra_hint(arr) if extra_hint else "") or fallback
        return Judgement(0.0, f"{BAD_MARK} {name}: not right." + (f" Hint: {tip}" if tip else "") + " No marks.",
                         "wrong")

    def _named(self, name: str, table: str, mistake: str, hint: str) -> Judgement:
        share = self.share(table, mistake)
        credit = (f" Partial credit for this mistake ({mistake}): {share:.0%} of the marks." if share else
                  " No marks.")
        return Judgement(share, f"{BAD_MARK} {name}: not right. Hint: {hint}{credit}", mistake)


# ------------------------------------------------------------------------------------ the parts
def undistortion_candidates(uv_observed_px, K, k, p) -> dict:
    """The pixels a Q2(2) answer may be: 'exact', 'once', and the classic wrong ones (by name)."""
    uv = np.asarray(uv_observed_px, dtype=float)
    K = np.asarray(K, dtype=float)
    xy = camera.pixel_to_normalized(uv, K)
    exact = camera.undistort_pixels(uv, K, k, p, method="exact")
    k1, k2, k3 = (list(k) + [0.0, 0.0, 0.0])[:3]
    r2 = float(xy @ xy)
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    tangential = camera.distort(xy, (0, 0, 0), p) - xy
    return dict(exact=exact, once=camera.undistort_pixels(uv, K, k, p, method="once"), observed=uv,
                one_step=camera.normalized_to_pixel((xy - tangential) / radial, K),
                normalized_exact=camera.pixel_to_normalized(exact, K),
                raw_pixels=camera.distort(uv, k, p),
                centred_only=camera.distort(uv - K[:2, 2], k, p) + K[:2, 2])


RAW_PIXEL_HINT = ("raw pixel coordinates went into the distortion formula (r^2 becomes huge): normalize "
                  "with K first, apply the model, convert back with K.")


def _follow(label: str) -> str:
    return f", consistent with {label} (follow-through: consistent working earns the marks after a mistake)"


def plausible_pixel(uv) -> bool:
    """A Q2(2) answer worth following through from: finite, not the zero vector, within 10^4 px."""
    return uv is not None and bool(np.any(np.abs(uv) > 1e-9)) and float(np.max(np.abs(uv))) < 1e4


def plausible_point(P, R, tol: float) -> bool:
    """A Q2(3) answer worth following through from: in front of the camera, not the zero vector, and
    moved by the rotation by more than 10 tolerances (a point on the rotation axis, the zero vector
    among them, cannot show that R was applied: with it, P' = t or P' = P + t would pass)."""
    if P is None or not np.all(np.isfinite(P)) or P[2] <= 0 or float(np.linalg.norm(P)) < 10 * tol:
        return False
    return float(np.linalg.norm(np.asarray(R) @ P - P)) > 10 * tol


def is_intrinsic(K) -> bool:
    return bool(np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 0] > 0 and K[1, 1] > 0)


class Assignment2:
    """The verdicts of Assignment 2's automatic parts for one key (data, tolerances, policy)."""

    def __init__(self, key):
        self.key, self.d = key, key.DATA
        self.j = Judge(key)
        d = self.d
        self.K = camera.intrinsic_matrix(d["fu_px"], d["fv_px"], d["du_px"], d["dv_px"])
        self.cand = undistortion_candidates(d["uv_observed_px"], self.K, d["k"], d["p"])

    def expected(self) -> dict:
        """Every expected value (for the tests' scans of messages and feedback)."""
        d, c = self.d, self.cand
        Ps = [camera.back_project(c[w], d["depth_m"], self.K) for w in ("exact", "once")]
        return {"Q1(1)": [self._depth()], "Q1(2)": [self._max_depth()], "Q2(2)": [c["exact"], c["once"]],
                "Q2(3)": [self.K, *Ps], "Q2(4)": [np.asarray(d["R"]) @ P + np.asarray(d["t_m"]) for P in Ps]}

    def _disparity(self) -> float:
        d = self.d
        return float(d["left_px"][d["baseline_axis"]] - d["right_px"][d["baseline_axis"]])

    def _depth(self) -> float:
        d = self.d
        return float(camera.stereo_depth(self._disparity(), d["focal_px"], d["baseline_m"]))

    def _max_depth(self) -> float:
        d = self.d
        return float(camera.max_depth(d["focal_px"], d["baseline_m"], d["min_disparity_px"]))

    def verdict(self, part: str, answers: dict, accept: str = "exact") -> Judgement:
        """The judgement of one automatic `part` from `answers` (name -> value); never raises on an answer."""
        if part not in AUTO_PARTS:
            raise ValueError(f"part must be one of {list(AUTO_PARTS)}, got {part!r}")
        if accept not in ACCEPT_VALUES:
            raise ValueError(f"accept must be one of {ACCEPT_VALUES}, got {accept!r}")
        ans = {n: answers.get(n, Missing(n)) for n in PART_ANSWERS[part]}
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            try:
                return getattr(self, "_" + part.replace("(", "_").replace(")", ""))(ans, accept)
            except Exception as exc:  # an answer no rule foresaw: no marks, a message, no traceback
                return Judgement(0.0, f"{BAD_MARK} {part}: the answer could not be marked ({type(exc).__name__}); "
                                      "it should be plain numbers or numpy arrays.", "unreadable")

    def marks(self, part: str, judgement: Judgement) -> float:
        top = MARKS[part]
        return float(min(top, max(0.0, round(float(judgement.score) * top, 2))))

    # -- Q1
    def _Q1_1(self, ans, accept):
        d = self.d
        Z, dsp = self._depth(), self._disparity()
        fb = d["focal_px"] * d["baseline_m"]
        left, right = np.asarray(d["left_px"], float), np.asarray(d["right_px"], float)
        given = ans["Z_m"]
        if _infinite(given):
            return Judgement(0.0, f"{BAD_MARK} Q1(1) depth Z_m: an infinite depth means a zero disparity: the "
                                  "pixels are (row, column), and the disparity is the difference of the columns. "
                                  "No marks.", "disparity along the wrong axis")
        mistakes = [
            (fb * abs(dsp), "f b d", "Z = f b / d: divide by the disparity, do not multiply."),
            (abs(dsp) / fb, "d / (f b)", "Z = f b / d, not d / (f b)."),
            (fb / float(np.hypot(*(left - right))), "distance between the pixels",
             "use the disparity along the baseline only, not the distance between the two pixels."),
        ]
        return self.j.judge("Q1(1) depth Z_m", "Q1(1)", given, [(Z, "")], shape=(), unit="m", mistakes=mistakes,
                            fallback="Z = f b / d with f in pixels, b in metres and d = u_L - u_R in pixels; the "
                                     "pixels are (row, column).")

    def _Q1_2(self, ans, accept):
        d = self.d
        if _infinite(ans["Z_max_m"]):
            return Judgement(0.0, f"{BAD_MARK} Q1(2) maximum depth Z_max_m: Z = f b / d grows without bound as "
                                  "d -> 0, but a disparity below one pixel cannot be measured. No marks.", "infinite")
        width = d["image_size_px"][d["baseline_axis"]]
        mistakes = [
            (float(camera.min_depth(d["focal_px"], d["baseline_m"], width)), "minimum depth",
             "that is the minimum depth (the largest disparity, the image width); the maximum depth belongs to "
             "the smallest disparity a matcher can resolve."),
            (self._max_depth() / 0.5, "half a pixel", "the question takes the smallest disparity as one whole pixel."),
        ]
        return self.j.judge("Q1(2) maximum depth Z_max_m", "Q1(2)", ans["Z_max_m"], [(self._max_depth(), "")],
                            shape=(), unit="m", mistakes=mistakes,
                            fallback="the maximum depth is Z = f b / d at the smallest disparity that can be measured.")

    # -- Q2
    def _Q2_2(self, ans, accept):
        c, K = self.cand, self.K
        wanted = ("exact", "once") if accept == "either" else (accept,)
        refs = [(c[w], f" ({CONVENTIONS[w]})") for w in wanted]
        mistakes = []
        if "once" not in wanted:
            mistakes.append((c["once"], "formula applied once",
                             "that is the formula applied once to the observed point, the shortcut notebook 15 "
                             "shows to be wrong for calibrated coefficients: invert the model instead."))
        if "exact" not in wanted:
            mistakes.append((c["exact"], "exact inverse", f"this course marks the convention 'once': {CONVENTIONS['once']}."))
        mistakes += [
            (c["observed"], "observed pixel", "that is the observed pixel unchanged: the distortion moves it by "
                                              "several pixels."),
            (c["normalized_exact"], "normalized coordinates", "these are normalized coordinates: convert back to "
                                                              "pixels with K."),
            (camera.pixel_to_normalized(c["once"], K), "normalized coordinates",
             "these are normalized coordinates: convert back to pixels with K."),
            (c["one_step"], "one fixed-point step", "that is one fixed-point step: repeat it until the point stops "
                                                    "moving (or use Newton) to reach the exact inverse."),
            (c["raw_pixels"], "raw pixels", RAW_PIXEL_HINT),
            (c["centred_only"], "centred only", "the pixel was centred but not divided by the focal lengths: "
                                                "normalize with K^-1 before the formula."),
        ]
        rounded = []
        for w in wanted:  # the normalized coordinates rounded before converting back to pixels
            xy = camera.pixel_to_normalized(c[w], K)
            rounded += [camera.normalized_to_pixel([round_sig(xy[0], n), round_sig(xy[1], n)], K) for n in range(2, 7)]

        def wrong_ref(arr):
            big = float(np.max(np.abs(arr)))
            return RAW_PIXEL_HINT if big > 1e4 else ("these look like normalized coordinates: convert back to "
                                                      "pixels with K." if big < 5 else "")

        return self.j.judge("Q2(2) uv_undistorted_px", "Q2(2)", ans["uv_undistorted_px"], refs, shape=(2,), unit="px",
                            mistakes=mistakes, rounded=rounded, extra_hint=wrong_ref,
                            fallback="normalize the pixel with K^-1, undistort the normalized point (invert the "
                                     "model), then convert back to pixels with K.")

    def _Q2_3(self, ans, accept):
        d, K0 = self.d, self.K
        jK = self.j.judge("Q2(3) intrinsic matrix K", "Q2(3) K", ans["K"], [(K0, "")], shape=(3, 3), unit="px",
                          mistakes=[
                              (K0.T, "K transposed", "K is transposed: the principal point (du, dv) goes in the last "
                                                     "column."),
                              (np.linalg.inv(K0), "K inverse", "that is K^-1 (pixels -> normalized); K maps "
                                                               "normalized -> pixels."),
                              (camera.intrinsic_matrix(d["fv_px"], d["fu_px"], d["du_px"], d["dv_px"]), "fu, fv swapped",
                               "fu and fv are swapped: fu multiplies x."),
                              (camera.intrinsic_matrix(d["fu_px"], d["fv_px"], d["dv_px"], d["du_px"]), "du, dv swapped",
                               "du and dv are swapped: du is the u (column) offset.")],
                          fallback="K = [[fu, 0, du], [0, fv, dv], [0, 0, 1]].")
        own_uv, _ = as_numbers(ans["uv_undistorted_px"], (2,))
        own_K, _ = as_numbers(ans["K"], (3, 3))
        Ks = [("K", K0)] + ([("your K", own_K)] if not jK.ok and own_K is not None and is_intrinsic(own_K) else [])
        wanted = ("exact", "once") if accept == "either" else (accept,)
        uvs = [(f"the {w} undistorted pixel", self.cand[w]) for w in wanted]
        if plausible_pixel(own_uv):
            uvs.append(("your Q2(2) answer uv_undistorted_px", own_uv))
        refs, mistakes, rounded = [], [], []
        Z = d["depth_m"]
        for lab, uv in uvs:
            for klab, Kj in Ks:
                mine = [x for x in (lab, klab) if x.startswith("your")]
                refs.append((camera.back_project(uv, Z, Kj), _follow(" and ".join(mine)) if mine else ""))
            P = camera.back_project(uv, Z, K0)
            mistakes += [
                (P / Z, "depth not applied", "multiply by the depth: P = Z K^-1 [u, v, 1]."),
                (P / np.linalg.norm(P) * Z, "range instead of depth",
                 "the depth is Z (along the optical axis), not the distance along the ray."),
                (Z * (K0 @ np.append(uv, 1.0)), "K instead of K^-1", "use K^-1 (pixels -> normalized), not K."),
                (Z * np.array([uv[0] / K0[0, 0], uv[1] / K0[1, 1], 1.0]), "principal point",
                 "subtract the principal point first: x = (u - du) / fu, y = (v - dv) / fv."),
            ]
        mistakes.insert(0, (camera.back_project(d["uv_observed_px"], Z, K0), "distorted pixel",
                            "the observed (distorted) pixel was back-projected; use the undistorted location."))
        jP = self.j.judge("Q2(3) point P_cam_m", "Q2(3) P", ans["P_cam_m"], refs, shape=(3,), unit="m",
                          mistakes=mistakes, rounded=rounded,
                          fallback="P = Z K^-1 [u, v, 1]^T: X = Z (u - du) / fu, Y = Z (v - dv) / fv.")
        split = getattr(self.key, "Q23_SPLIT", {"K": 4, "P": 6})
        score = (split["K"] * jK.score + split["P"] * jP.score) / (split["K"] + split["P"])
        return Judgement(score, jK.message + "\n" + jP.message, "; ".join(m for m in (jK.mistake, jP.mistake) if m))

    def _Q2_4(self, ans, accept):
        d = self.d
        R, t = np.asarray(d["R"], float), np.asarray(d["t_m"], float)
        own_P, _ = as_numbers(ans["P_cam_m"], (3,))
        wanted = ("exact", "once") if accept == "either" else (accept,)
        Ps = [("the reference point", camera.back_project(self.cand[w], d["depth_m"], self.K)) for w in wanted]
        note = ""
        if own_P is not None and plausible_point(own_P, R, self.key.TOLERANCES["m"]):
            Ps.append(("your Q2(3) answer P_cam_m", own_P))
        elif own_P is not None and not any(_err(own_P, P) <= self.key.TOLERANCES["m"] for _, P in Ps):
            note = (" (No follow-through from your Q2(3) point: it is not in front of the camera, or the rotation "
                    "does not move it, so it cannot show that R was applied.)")
        refs, mistakes = [], []
        for lab, P in Ps:
            refs.append((R @ P + t, _follow(lab) if lab.startswith("your") else ""))
            mistakes += [
                (R.T @ P + t, "R^T", "R^T was applied instead of R: P' = R P + t multiplies P by R as given."),
                (R @ (P + t), "translated before rotating", "rotate first, then translate: P' = R P + t."),
                (R.T @ (P - t), "inverse transform", "that is the inverse transform R^T (P - t)."),
                (P + t, "rotation left out", "the rotation is missing: P' = R P + t."),
                (R @ P, "translation left out", "the translation is missing: P' = R P + t."),
                (t, "rotation left out", "P' = R P + t needs the point P of Q2(3), not only t."),
            ]
        jd = self.j.judge("Q2(4) transformed point P_new_m", "Q2(4)", ans["P_new_m"], refs, shape=(3,), unit="m",
                          mistakes=mistakes, fallback="P' = R P + t: rotate the point with R, then add t.")
        jd.message += note
        return jd


def _infinite(a) -> bool:
    try:
        v = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        return False
    return not isinstance(a, (str, bytes)) and v.size == 1 and not np.isfinite(v.flat[0])
