# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Tracking error of a bag: :func:`analyze_bag` and its result, :class:`BagAnalysis`.

The error comes from the error topic, from the rt_controller's batched
telemetry (every sample with its own k, t, e, u and flags), or from
``reference - position`` aligned by stamp.  e_RMS and max|e| follow the simulator's metric rule
(:func:`cglp_core.sim.metrics.metrics`) when ``skip_s`` is given, so a bag
compares with ``cglp simulate``.  Gaps, duplicates and out-of-order stamps
are counted against the sample rate (given, or inferred from the stamps);
for telemetry, gaps are holes in the sample index k (skipped deadlines) and
the flagged samples are counted (``BagAnalysis.telemetry``);
``/diagnostics`` statuses are tallied.  ``BagAnalysis.plot`` draws the error
and its spectrum, as python-control's response objects plot themselves.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math
from pathlib import Path

from cglp_core.errors import ParameterError
from cglp_ros.bag.errors import BagError, MissingTopicError
from cglp_ros.bag.layout import interrupted_note
from cglp_ros.bag.names import in_namespace, resolve_topics
from cglp_ros.bag.reader import BagReader, check_contents, ENGINES, topic_list
from cglp_ros.bag.sinks import FieldSink, RawSink, TelemetrySink
from cglp_ros.wire import topics as T
import numpy as np

__all__ = ['BagAnalysis', 'analyze_bag', 'format_analysis', 'infer_fs', 'summarize_diagnostics',
           'SOURCES', 'LEVELS']

SOURCES = ('auto', 'error', 'telemetry', 'reference-position')
#: Relative difference between a given sample rate and the stamps' that is a mismatch.
FS_MISMATCH = 0.01
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


@dataclass
class BagAnalysis:
    """
    Tracking-error summary of one bag, as :func:`analyze_bag` returns it.

    Errors are in nanometres, times in seconds.  ``samples`` counts the error
    samples analysed; ``gaps``/``missing_samples`` are counted against
    ``fs_hz`` (for telemetry: holes in k); ``complete`` is False if anything
    in the bag is missing, cut or damaged, and ``notes`` say what.  ``t`` and
    ``e`` hold the signal itself (seconds, metres) and are left out of
    :meth:`to_dict`.  ``telemetry`` is None unless the source is the batched
    telemetry; then it holds the timing accounting (see :func:`analyze_bag`).
    """

    path: str
    source: str                     # 'error', 'telemetry' or 'reference-position'
    topics_used: list[str]
    field: str
    storage: str
    samples: int
    e_rms_nm: float
    e_max_nm: float
    skip_s: float                   # leading seconds left out of e_rms_nm / e_max_nm
    e_mean_nm: float
    t_start_s: float
    t_end_s: float
    span_s: float
    fs_hz: float | None
    fs_inferred: bool
    expected_samples: int | None
    gaps: int
    missing_samples: int
    largest_gap_samples: int
    duplicates: int
    out_of_order: int
    unmatched: dict[str, int]
    diagnostics: dict
    bag_messages: int               # messages in the bag (all topics) as read
    topic_counts: dict[str, int]
    parts: int
    complete: bool
    notes: list[str]
    stamp_source: str               # 'header', 'bag' or 'telemetry' (its t field)
    t: np.ndarray = field(repr=False, default=None)    # sample times [s]
    e: np.ndarray = field(repr=False, default=None)    # error [m]
    telemetry: dict | None = None   # timing accounting of a telemetry source

    def to_dict(self) -> dict:
        """
        Every field but ``t`` and ``e``, for strict JSON.

        A non-finite number (an inf or NaN sample makes e_RMS inf or NaN) is
        not JSON: it becomes ``None`` and a note names the field and value.
        """
        d = asdict(self)
        d.pop('t')
        d.pop('e')
        notes = d['notes'] = list(d['notes'])
        for key, value in d.items():
            if isinstance(value, float) and not math.isfinite(value):
                d[key] = None
                bad = int((~np.isfinite(self.e)).sum()) if self.e is not None else 0
                notes.append(f'{key} is {value} ({bad} non-finite error sample(s)); '
                             'written as null')
        return d

    def plot(self, target=None):
        """
        Plot the error against time and its amplitude spectrum.

        Parameters
        ----------
        target : str, Path, matplotlib Axes or pair of Axes, optional
            A file path: write a two-panel png there.  One Axes: draw the
            error against time into it.  A pair: error and spectrum.  None:
            a new two-panel figure.

        Returns
        -------
        matplotlib.figure.Figure or Path
            The figure drawn into, or the file written (``.png`` added to a
            path without suffix).

        Examples
        --------
        >>> analysis = analyze_bag('bag')             # doctest: +SKIP
        >>> analysis.plot('error.png')                # doctest: +SKIP

        """
        from cglp_ros.bag.plot import plot_analyses, plot_analysis
        if target is None or isinstance(target, (str, Path)):
            return plot_analyses([self], target)
        if isinstance(target, (tuple, list)):
            plot_analysis(self, *target)
            return target[0].figure
        plot_analysis(self, target)
        return target.figure


def infer_fs(stamps_ns: np.ndarray) -> float | None:
    """
    Sample rate from stamps: 1 / mean of the regular steps (steps < 1.5 x median).

    Returns None for fewer than two distinct stamps; a rate within 1 ppm of
    an integer is rounded to it.
    """
    # sort + mask rather than np.unique: numpy's hash-based unique is ~10x slower
    # on 600k stamps (0.26 s of a 0.6 s analysis), and the stamps come sorted.
    s = np.sort(np.asarray(stamps_ns, np.int64))
    s = s[np.concatenate(([True], s[1:] != s[:-1]))] if len(s) else s
    if len(s) < 2:
        return None
    d = np.diff(s).astype(np.float64)
    med = float(np.median(d))
    regular = d[d < 1.5 * med]
    fs = 1e9 / float(regular.mean())
    nearest = round(fs)
    if nearest and abs(fs - nearest) <= 1e-6 * fs:
        fs = float(nearest)
    return fs


def _gap_stats(stamps_ns: np.ndarray, fs: float | None):
    if fs is None or len(stamps_ns) < 2:
        return 0, 0, 0
    steps = np.rint(np.diff(stamps_ns).astype(np.float64) * fs / 1e9).astype(np.int64)
    big = steps > 1
    return int(big.sum()), int((steps[big] - 1).sum()), int(steps.max(initial=0) - 1) \
        if big.any() else 0


def _index_gap_stats(k: np.ndarray):
    """
    Count the holes in a sample index k (sorted by time; a step down is a new activation).

    Returns
    -------
    tuple of int
        ``(gaps, missing, largest, activations, skipped_before_first)``:
        holes, indices missing in them, the largest hole, activations seen
        and the indices skipped before the first recorded sample of each
        activation (k counts from activation).

    """
    if len(k) == 0:
        return 0, 0, 0, 0, 0
    steps = np.diff(k)
    restart = steps <= 0
    big = steps > 1
    holes = steps[big] - 1
    firsts = np.concatenate((k[:1], k[1:][restart]))
    return (int(big.sum()), int(holes.sum()), int(holes.max(initial=0)),
            int(len(firsts)), int(firsts.sum()))


def _telemetry_rate(k: np.ndarray, t: np.ndarray) -> float | None:
    """
    Estimate the sample rate from k against the node-clock stamps of the first activation.

    The deadlines are absolute (k / fs from the start), so the slope over the
    run is exact but for the jitter of its two ends; a rate within 0.1 % of
    an integer number of Hz is rounded to it.
    """
    if len(k) < 2:
        return None
    restart = np.flatnonzero(np.diff(k) <= 0)
    end = int(restart[0]) if len(restart) else len(k) - 1
    if end < 1 or not t[end] > t[0]:
        return None
    fs = float(k[end] - k[0]) / float(t[end] - t[0])
    nearest = round(fs)
    if nearest and abs(fs - nearest) <= 1e-3 * fs:
        fs = float(nearest)
    return fs


def summarize_diagnostics(sink: RawSink | None, namespace: str | None = None) -> dict:
    """
    Count ``/diagnostics`` statuses by level and by (level, name, message).

    ``namespace`` (``'/axis1'``; '' = the root) keeps the statuses of that
    namespace's nodes only (:func:`cglp_ros.bag.names.in_namespace`):
    ``/diagnostics`` is shared by every axis, so one axis's bag holds the
    others' too.  None keeps all.

    Returns
    -------
    dict
        ``messages``, ``statuses``, ``levels`` (level name -> count) and
        ``entries`` (most frequent first).

    """
    out = {'messages': 0, 'statuses': 0, 'levels': {}, 'entries': []}
    if sink is None or not len(sink):
        return out
    entries: dict[tuple, int] = {}
    levels: dict[str, int] = {}
    for batch in sink.batches:
        if batch.msgtype != T.DIAGNOSTIC_ARRAY:
            raise BagError(f'{batch.source}: {batch.topic} is a {batch.msgtype}, not a '
                           f'{T.DIAGNOSTIC_ARRAY}; choose the diagnostics topic')
    for msg in sink.messages():
        out['messages'] += 1
        for st in msg.status:
            if not in_namespace(st.name, namespace):
                continue
            lvl = st.level if isinstance(st.level, int) else int.from_bytes(st.level, 'little')
            name = LEVELS.get(lvl, str(lvl))
            levels[name] = levels.get(name, 0) + 1
            key = (name, st.name, st.message)
            entries[key] = entries.get(key, 0) + 1
            out['statuses'] += 1
    out['levels'] = levels
    out['entries'] = [{'level': k[0], 'name': k[1], 'message': k[2], 'count': n}
                      for k, n in sorted(entries.items(), key=lambda kv: (-kv[1], kv[0]))]
    return out


def analyze_bag(path, error_topic: str | None = T.ERROR, reference_topic: str | None = T.REFERENCE,
                position_topic: str | None = T.ENCODER, fs: float | None = None, *,
                diagnostics_topic: str | None = T.DIAGNOSTICS, field: str = 'position[0]',
                source: str = 'auto', recover: bool = False,
                engine: str = 'fast', skip_s: float = 0.0,
                telemetry_topic: str | None = T.RT_TELEMETRY, required=()) -> BagAnalysis:
    """
    Tracking error of one bag: from ``error_topic``, telemetry, or ``r - y`` by stamp.

    Parameters
    ----------
    path : str or Path
        Bag directory (one or several storage files), older recorder
        directory with ``split_NNNN`` bags, or storage file.
    error_topic, reference_topic, position_topic : str or None
        Where the error, or the reference and the position, are.
    fs : float, optional
        Sample rate [Hz] for gap counting; inferred from the stamps if None.
    diagnostics_topic : str or None
        ``diagnostic_msgs/DiagnosticArray`` topic to tally; None skips it.
    field : str
        The field holding the value (``position[0]``).
    source : {'auto', 'error', 'telemetry', 'reference-position'}
        'auto' takes the error topic if it has messages, else the telemetry
        topic if it has, else r - y.
    recover : bool
        Analyse what a truncated or damaged bag still holds instead of
        raising :class:`~cglp_ros.bag.errors.TruncatedBagError`; skip (and
        note) a telemetry batch with a malformed layout instead of raising.
    engine : {'fast', 'rosbags'}
        Reader (:class:`~cglp_ros.bag.reader.BagReader`).
    skip_s : float
        Leave the first seconds out of e_RMS and max|e| with
        :func:`cglp_core.sim.metrics.metrics`, the simulator's own rule (its
        default, 0.1 s, makes a bag comparable with ``cglp simulate``).
    telemetry_topic : str or None
        The rt_controller's batched ``std_msgs/Float64MultiArray`` telemetry.
        Its samples are stamped with their node-clock ``t``; gaps are holes
        in ``k``.
    required : iterable of str
        The keywords among ``error_topic``, ``reference_topic``,
        ``position_topic`` and ``telemetry_topic`` that the caller chose
        (a user's flag): each must name a topic of the bag, else
        :class:`~cglp_ros.bag.errors.MissingTopicError` lists the bag's
        topics (instead of falling back to another source).

    Returns
    -------
    BagAnalysis
        Duplicated stamps count once (the first in bag order).  Samples
        missing in the sample index (gaps of the error signal, or what the
        recorder says it lost in the bag's ``custom_data``,
        :mod:`cglp_ros.bag.losses`) make it incomplete, with a note saying
        how many; so does a storage file analysed without the rest of its
        bag.  For
        telemetry, ``telemetry`` holds ``batches``, ``skipped_batches``,
        ``activations``, ``first_k``, ``last_k``, ``skipped_deadlines``
        (holes in k plus the indices before the first recorded sample of each
        activation), ``missed_deadline``, ``late_start``, ``faults``,
        ``gamma_switches`` and ``saturated`` (samples with that flag) and
        ``u_max_v``.

    Raises
    ------
    BagError
        Unusable input (a subclass says which: not a bag, truncated, missing
        topic, empty).
    ParameterError
        A bad argument; ``fs`` that does not match the rate at which the
        bag's sample stamps step (more than 1 % apart).

    """
    if source not in SOURCES:
        raise ParameterError(f'source: {source!r} is not auto, error, telemetry or '
                             'reference-position')
    if fs is not None and not (math.isfinite(fs) and fs > 0):
        raise ParameterError(f'fs: {fs!r} must be a positive number of Hz')
    if engine not in ENGINES:
        raise ParameterError(f'engine: {engine!r} is not fast or rosbags')
    if not (math.isfinite(skip_s) and skip_s >= 0):
        raise ParameterError(f'skip_s: {skip_s!r} must be a number of seconds >= 0')
    path = Path(path)
    reader = BagReader(path, engine=engine)
    meta_counts = reader.metadata_counts()
    # relative defaults (cglp/error) find /axis1/cglp/error in a namespaced bag
    namespace = None
    chosen = {'--error-topic': error_topic, '--reference-topic': reference_topic,
              '--position-topic': position_topic, '--telemetry-topic': telemetry_topic,
              '--diagnostics-topic': diagnostics_topic}
    if any(t and not t.startswith('/') for t in chosen.values()):
        available = meta_counts if meta_counts is not None else reader.topics()
        resolved, namespace = resolve_topics(available, chosen, dict(zip(chosen, (
            T.ERROR, T.REFERENCE, T.ENCODER, T.RT_TELEMETRY, T.DIAGNOSTICS))))
        (error_topic, reference_topic, position_topic, telemetry_topic,
         diagnostics_topic) = resolved.values()
    chosen_topics = {'error_topic': error_topic, 'reference_topic': reference_topic,
                     'position_topic': position_topic, 'telemetry_topic': telemetry_topic}
    unknown = [kw for kw in required if chosen_topics.get(kw)]
    if unknown:
        available = meta_counts if meta_counts is not None else reader.counts()
        for kw in unknown:
            if chosen_topics[kw] not in available:
                listed = ', '.join(f'{t} ({n})' for t, n in sorted(available.items()))
                raise MissingTopicError(f'{kw}: {chosen_topics[kw]} is not a topic of {path} '
                                        f'(topics in the bag: {listed or "none"})')
    sinks: dict = {}
    want_error = source in ('auto', 'error') and error_topic
    error_listed = meta_counts is None or bool(meta_counts.get(error_topic))
    telemetry_listed = meta_counts is None or bool(meta_counts.get(telemetry_topic))
    want_telemetry = bool(telemetry_topic) and (source == 'telemetry' or (
        source == 'auto' and (meta_counts is None or (not error_listed and telemetry_listed))))
    want_ry = source == 'reference-position' or (
        source == 'auto' and (meta_counts is None or not (error_listed or telemetry_listed)))
    if source == 'telemetry' and not telemetry_topic:
        raise ParameterError('telemetry_topic is needed for source telemetry')
    if want_error:
        sinks[error_topic] = FieldSink(field)
    if want_telemetry:
        if telemetry_topic in sinks:
            raise ParameterError(f'telemetry_topic: {telemetry_topic} is also the error topic')
        sinks[telemetry_topic] = TelemetrySink(recover=recover)
    if want_ry:
        for t in (reference_topic, position_topic):
            if not t:
                raise ParameterError('reference and position topics are needed for r - y')
            sinks.setdefault(t, FieldSink(field))
    diag = None
    if diagnostics_topic:
        if diagnostics_topic in sinks:
            raise ParameterError(f'diagnostics_topic: {diagnostics_topic} is also a signal topic '
                                 'of this analysis; choose another (or "" to skip diagnostics)')
        diag = sinks[diagnostics_topic] = RawSink()
    contents = reader.read(sinks)
    check_contents(contents, recover)

    unmatched: dict[str, int] = {}
    telemetry = None
    if want_error and sinks[error_topic].count:
        used, src = [error_topic], 'error'
        stamps, e, _ = sinks[error_topic].arrays()
        header = sinks[error_topic].header_stamps
    elif want_telemetry and sinks[telemetry_topic].count:
        used, src, header = [telemetry_topic], 'telemetry', True
        telemetry = sinks[telemetry_topic].arrays()
        stamps = np.rint(telemetry['t'] * 1e9).astype(np.int64)
        e = telemetry['e']
    elif want_ry and sinks[reference_topic].count and sinks[position_topic].count:
        used, src = [reference_topic, position_topic], 'reference-position'
        rs, rv, _ = sinks[reference_topic].arrays()
        ys, yv, _ = sinks[position_topic].arrays()
        header = sinks[reference_topic].header_stamps and sinks[position_topic].header_stamps
        ru, ri = np.unique(rs, return_index=True)
        yu, yi = np.unique(ys, return_index=True)
        stamps, ia, ib = np.intersect1d(ru, yu, assume_unique=True, return_indices=True)
        e = rv[ri[ia]] - yv[yi[ib]]
        unmatched = {reference_topic: int(len(rs) - len(stamps)),
                     position_topic: int(len(ys) - len(stamps))}
        if len(stamps) == 0:
            raise MissingTopicError(f'{path}: {reference_topic} and {position_topic} share no '
                                    'stamp; cannot form e = r - y')
    else:
        if source == 'error':
            what = f'no messages on {error_topic}'
        elif source == 'telemetry':
            what = f'no telemetry samples on {telemetry_topic}'
        elif source == 'reference-position':
            what = f'no messages on both {reference_topic} and {position_topic}'
        else:
            what = (f'no messages on {error_topic}, nor on both {reference_topic} and '
                    f'{position_topic}')
        raise MissingTopicError(f'{path}: {what}; {topic_list(contents)} (choose topics with '
                                '--error-topic or --reference-topic/--position-topic)')

    out_of_order = int((np.diff(stamps) < 0).sum()) if len(stamps) > 1 else 0
    order = np.argsort(stamps, kind='stable')
    stamps, e = stamps[order], e[order]
    notes = list(contents.notes)
    skipped_batches = []
    if telemetry is not None:
        telemetry = {name: values[order] for name, values in telemetry.items()}
        skipped_batches = sinks[telemetry_topic].skipped
        notes.extend(skipped_batches)
    # A sample recorded twice (a split copied in twice, two publishers) must count
    # once: keep the first in bag order, and say so if the copies disagree.
    first = np.concatenate(([True], stamps[1:] != stamps[:-1])) if len(stamps) else \
        np.zeros(0, bool)
    duplicates = int(len(stamps) - first.sum())
    if duplicates:
        group = np.cumsum(first) - 1
        differ = int((e[~first] != e[first][group[~first]]).sum())
        if differ:
            notes.append(f'{differ} of {duplicates} duplicate stamp(s) carry another value '
                         '(recordings of different runs mixed?); the first in bag order is kept')
        stamps, e = stamps[first], e[first]
        if telemetry is not None:
            telemetry = {name: values[first] for name, values in telemetry.items()}
    t = stamps / 1e9
    span = float(t[-1] - t[0])
    timing = None
    if fs is not None:
        stepped = infer_fs(stamps) if telemetry is None else \
            _telemetry_rate(telemetry['k'], t)
        # The stamps are k/fs to the nanosecond, so their rate is exact to 1 ppm; a rate
        # more than 1 % off is another rate (a jittered receive time is noted, not refused).
        if stepped and abs(float(fs) / stepped - 1.0) > FS_MISMATCH:
            what = (f'fs: {fs:g} Hz does not match {path}: its stamps ({", ".join(used)}) '
                    f'step at {stepped:g} Hz')
            if header:
                raise ParameterError(f'{what}; give {stepped:g} or leave it out (inferred)')
            notes.append(f'{what} (bag receive times); the given rate is used')
    if telemetry is None:
        fs_used = float(fs) if fs is not None else infer_fs(stamps)
        gaps, missing, largest = _gap_stats(stamps, fs_used)
        expected = int(round(span * fs_used)) + 1 if fs_used else None
        if missing:
            notes.append(f'{missing} sample(s) missing in {gaps} gap(s) of the sample index '
                         f'of {", ".join(used)} (largest {largest}) at {fs_used:g} Hz')
    else:
        fs_used = float(fs) if fs is not None else _telemetry_rate(telemetry['k'], t)
        gaps, missing, largest, activations, before_first = _index_gap_stats(telemetry['k'])
        expected = int(len(e)) + missing
        timing = _telemetry_accounting(telemetry, len(sinks[telemetry_topic].blocks),
                                       len(skipped_batches), activations,
                                       missing + before_first)
    if skip_s:
        from cglp_core.sim.metrics import metrics
        m = metrics(e, fs_used or 1.0, skip_s)
        rms, e_max = m['e_rms'], m['e_max']
    else:
        rms, e_max = float(np.sqrt(np.mean(np.square(e)))), float(np.max(np.abs(e)))
    recorder_notes = _recorder_notes(reader)
    part_note = part_of_bag_note(path)
    notes.extend(recorder_notes + ([part_note] if part_note else []))
    complete = not (contents.truncated or skipped_batches or recorder_notes or part_note
                    or (telemetry is None and missing))
    cut = interrupted_note(path)          # a run cut by Ctrl-C: a well-formed, short bag
    if cut:
        complete = False
        notes.append(cut)
    return BagAnalysis(
        path=str(path), source=src, topics_used=used,
        field='e' if src == 'telemetry' else field, storage=contents.storage,
        samples=int(len(e)), e_rms_nm=rms * 1e9, e_max_nm=e_max * 1e9, skip_s=float(skip_s),
        e_mean_nm=float(np.mean(e)) * 1e9, t_start_s=float(t[0]), t_end_s=float(t[-1]),
        span_s=span, fs_hz=fs_used, fs_inferred=fs is None, expected_samples=expected,
        gaps=gaps, missing_samples=missing, largest_gap_samples=largest,
        duplicates=duplicates, out_of_order=out_of_order, unmatched=unmatched,
        diagnostics=summarize_diagnostics(diag, namespace), bag_messages=contents.message_count,
        topic_counts=dict(sorted(contents.topic_counts.items())), parts=len(contents.parts),
        complete=complete, notes=notes,
        stamp_source='telemetry' if timing else 'header' if header else 'bag', t=t, e=e,
        telemetry=timing)


def _recorder_notes(reader: BagReader) -> list[str]:
    """Say what the recorder reported lost in each bag's custom_data (:mod:`..losses`)."""
    from cglp_ros.bag.losses import loss_note
    notes = []
    for unit in reader.units:
        if unit.metadata is None:
            continue
        try:
            info = reader.metadata(unit)
        except BagError:
            continue                       # unreadable metadata is noted by the read
        note = loss_note(info.get('custom_data'))
        if note:
            notes.append(f'{unit.directory}: {note}')
    return notes


def part_of_bag_note(path) -> str | None:
    """
    Say so when ``path`` is one storage file of a bag whose metadata.yaml lists more.

    ``cglp analyze BAG/BAG_3.mcap`` analyses that file alone; the result is
    then a part of the recording, not the recording.
    """
    from cglp_ros.bag.layout import load_metadata
    path = Path(path)
    meta = path.parent / 'metadata.yaml'
    if not (path.is_file() and path.name != 'metadata.yaml' and meta.is_file()):
        return None
    try:
        files = list(load_metadata(meta).get('relative_file_paths') or [])
    except BagError:
        return None
    if len(files) < 2 or path.name not in files:
        return None
    return (f'{path} is 1 of the {len(files)} storage files of the bag {path.parent}; '
            f'only this file is analysed (give {path.parent} for the whole bag)')


def _telemetry_accounting(telemetry: dict, batches: int, skipped_batches: int,
                          activations: int, skipped_deadlines: int) -> dict:
    """Tally the flags and the sample index of unpacked telemetry (see :func:`analyze_bag`)."""
    flags, k = telemetry['flags'], telemetry['k']

    def flagged(bit):
        return int(np.count_nonzero(flags & bit))
    return {'batches': batches, 'skipped_batches': skipped_batches,
            'activations': activations, 'first_k': int(k[0]), 'last_k': int(k[-1]),
            'skipped_deadlines': skipped_deadlines,
            'missed_deadline': flagged(T.RT_FLAG_MISSED), 'late_start': flagged(T.RT_FLAG_LATE),
            'faults': flagged(T.RT_FLAG_FAULT), 'gamma_switches': flagged(T.RT_FLAG_SWITCH),
            'saturated': flagged(T.RT_FLAG_SATURATED),
            'u_max_v': float(np.max(np.abs(telemetry['u'])))}


def format_analysis(a: BagAnalysis) -> str:
    """Human-readable summary of one analysis (several lines)."""
    src = a.topics_used[0] if len(a.topics_used) == 1 else \
        f'{a.topics_used[0]} - {a.topics_used[1]}'
    fs = f'{a.fs_hz:.6g} Hz ({"inferred" if a.fs_inferred else "given"})' if a.fs_hz else 'n/a'
    lines = [
        f'{a.path}  [{a.storage}, {a.parts} file(s), {a.bag_messages} messages'
        f'{"" if a.complete else ", TRUNCATED"}]',
        f'  signal       {src} {a.field} (stamps: {a.stamp_source})',
        f'  e_RMS        {a.e_rms_nm:.6g} nm',
        f'  max|e|       {a.e_max_nm:.6g} nm   (mean {a.e_mean_nm:.4g} nm)',
        f'  samples      {a.samples}' + (f' of {a.expected_samples} expected'
                                         if a.expected_samples else ''),
        f'  time span    {a.t_start_s:.6f} .. {a.t_end_s:.6f} s ({a.span_s:.6g} s), fs {fs}',
        f'  gaps         {a.gaps} ({a.missing_samples} missing samples, largest '
        f'{a.largest_gap_samples}), {a.duplicates} duplicate(s) (excluded), '
        f'{a.out_of_order} out of order',
    ]
    if a.telemetry:
        tm = a.telemetry
        lines.append(f'  deadlines    {tm["skipped_deadlines"]} skipped (k {tm["first_k"]}..'
                     f'{tm["last_k"]}, {tm["activations"]} activation(s)), '
                     f'{tm["missed_deadline"]} missed, {tm["late_start"]} late start(s)')
        lines.append(f'  flags        {tm["faults"]} fault(s), {tm["gamma_switches"]} gamma '
                     f'switch(es), {tm["saturated"]} saturated; max|u| {tm["u_max_v"]:.4g} V')
        lines.append(f'  batches      {tm["batches"]} unpacked, {tm["skipped_batches"]} '
                     'malformed skipped')
    if a.unmatched and any(a.unmatched.values()):
        lines.append('  unmatched    ' + ', '.join(f'{t}: {n}' for t, n in a.unmatched.items()))
    d = a.diagnostics
    if d['messages']:
        levels = ', '.join(f'{k} {v}' for k, v in sorted(d['levels'].items()))
        lines.append(f'  diagnostics  {d["messages"]} messages, {d["statuses"]} statuses '
                     f'({levels})')
        for ent in d['entries'][:10]:
            lines.append(f'    {ent["count"]:>6} x {ent["level"]:<5} {ent["name"]}: '
                         f'{ent["message"]}')
    else:
        lines.append('  diagnostics  none')
    for note in a.notes:
        lines.append(f'  note         {note}')
    return '\n'.join(lines)
