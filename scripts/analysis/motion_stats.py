#!/usr/bin/env python3
"""Motion statistics of a dataset folder, straight from DIR/manifest.jsonl and
DIR/seq/<id>.safetensors with numpy: an independent check of the "motion" group of
`hoigpt data stats DIR --json` (src/hoi/data/motion.h has the definitions).

  python3 scripts/analysis/motion_stats.py DIR [--split S] [--compare STATS.json [--tol 1e-6]]

Prints the group's statistics as JSON (every sequence, or the split S). With --compare it also
reads a `data stats --json` output, compares the same group key by key and exits 1 when a value
differs by more than --tol (absolute).

Definitions: speed v[t] = |p[t+1] - p[t-1]| * fps / 2 for t = 1 .. T-2 (none when T < 3), p = a
wrist (columns 96-98 left, 195-197 right) or the object translation (205-207); the articulation
angle is column 198; quantiles interpolate linearly (numpy's default percentile).
"""
import argparse, json, os, sys
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from st import load  # noqa: E402

LEFT_WRIST, RIGHT_WRIST, ARTICULATION, OBJECT = 96, 195, 198, 205
MOVING_MPS, ARTICULATION_MIN_RAD = 0.05, 1e-3


def speeds(frames, column, fps):
    """Centred-difference speeds of the 3-vector at `column`, interior frames 1 .. T-2."""
    p = frames[:, column:column + 3].astype(np.float64)
    return np.linalg.norm(p[2:] - p[:-2], axis=1) * fps / 2.0


def runs(mask):
    """Lengths of the maximal runs of True in a boolean array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


def q(values, p):
    return float(np.percentile(values, 100 * p)) if len(values) else 0.0


def group(dir_, rows):
    hand, peaks, obj_peaks, ranges, bouts, spans, lengths = [], [], [], [], [], [], []
    speed_sequences = 0
    for r in rows:
        f = load(os.path.join(dir_, 'seq', r['id'] + '.safetensors'))['frames']
        fps = float(r.get('fps', 20))
        T = f.shape[0]
        if f.ndim != 2 or f.shape[1] != 208:
            sys.exit("sequence '%s': frames are %s, not [T, 208]" % (r['id'], f.shape))
        if T != r['n_frames']:
            sys.exit("sequence '%s': %d frames, the manifest says %d" % (r['id'], T, r['n_frames']))
        if not np.isfinite(f).all():
            t, c = np.argwhere(~np.isfinite(f))[0]
            sys.exit("sequence '%s': frame %d column %d is NaN or infinite" % (r['id'], t, c))
        lengths.append(T / fps)
        if T > 0:
            a = f[:, ARTICULATION].astype(np.float64)
            if a.max() - a.min() > ARTICULATION_MIN_RAD:
                ranges.append(a.max() - a.min())
        if T < 3:
            continue
        speed_sequences += 1
        for c in (LEFT_WRIST, RIGHT_WRIST):
            v = speeds(f, c, fps)       # v[i] is frame i + 1
            hand.extend(v[0::2])        # frames 1, 3, 5, ...
            peaks.append(v.max())
        v = speeds(f, OBJECT, fps)
        obj_peaks.append(v.max())
        moving = v > MOVING_MPS
        bouts.extend(runs(moving) / fps)
        if moving.any():
            idx = np.flatnonzero(moving)
            spans.append((idx[-1] - idx[0] + 1) / fps)
    n = len(rows)
    return {
        'sequences': n,
        'speed_sequences': speed_sequences,
        'hand_speed_samples': len(hand),
        'hand_speed_median_mps': q(hand, 0.5),
        'hand_speed_p90_mps': q(hand, 0.9),
        'hand_peak_pairs': len(peaks),
        'hand_peak_speed_median_mps': q(peaks, 0.5),
        'object_peak_speed_median_mps': q(obj_peaks, 0.5),
        'articulation_sequences': len(ranges),
        'articulation_range_median_rad': q(ranges, 0.5),
        'object_bouts': len(bouts),
        'object_bout_median_s': q(bouts, 0.5),
        'object_active_sequences': len(spans),
        'object_active_span_median_s': q(spans, 0.5),
        'length_median_s': q(lengths, 0.5),
        'length_p90_s': q(lengths, 0.9),
        'length_max_s': q(lengths, 1.0),
        'share_over_20s': float(np.mean(np.array(lengths) > 20)) if n else 0.0,
        'share_over_30s': float(np.mean(np.array(lengths) > 30)) if n else 0.0,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('dir')
    ap.add_argument('--split', help='train, val or test (default: every sequence)')
    ap.add_argument('--compare', help="a `hoigpt data stats DIR --json` output to check against")
    ap.add_argument('--tol', type=float, default=1e-6, help='largest absolute difference allowed by --compare')
    a = ap.parse_args()
    rows = [json.loads(l) for l in open(os.path.join(a.dir, 'manifest.jsonl')) if l.strip()]
    if a.split:
        rows = [r for r in rows if r['split'] == a.split]
        if not rows:
            sys.exit('%s holds no sequence of split %s' % (a.dir, a.split))
    out = group(a.dir, rows)
    print(json.dumps(out, indent=2))
    if a.compare:
        stats = json.load(open(a.compare))
        ref = (stats['splits'][a.split] if a.split else stats['all'])['motion']
        worst, bad = 0.0, []
        for k, v in out.items():
            d = abs(v - ref[k])
            worst = max(worst, d)
            if d > a.tol:
                bad.append('%s: python %.9g, C++ %.9g' % (k, v, ref[k]))
        missing = sorted(set(ref) - set(out))
        print('compared %d keys with %s (%s): largest difference %.3g%s' %
              (len(out), a.compare, a.split or 'all', worst, '; C++ only: ' + ', '.join(missing) if missing else ''),
              file=sys.stderr)
        if bad:
            print('differ by more than %g:\n  %s' % (a.tol, '\n  '.join(bad)), file=sys.stderr)
            sys.exit(1)


if __name__ == '__main__':
    main()
