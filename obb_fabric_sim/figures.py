"""The figures and numbers of docs/digital-twin.md (`obb-fabric sim figures --out DIR`)."""

import json
import pathlib
import time

import numpy as np

from obb_fabric.cell_geometry import PAPER_CASES, START
from obb_fabric_sim.cell import SimCell, run_trial
from obb_fabric_sim.collect import REST_TIME, make_trajectory

CASE1 = PAPER_CASES[0]
#: Control points of the repeat experiment (like the paper's Fig. 10: 20 trials each) [m].
SPREAD_CONTROLS = ((0.05, -0.94), (0.15, -0.94), (-0.05, -0.92))


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def rest_figure(path, physics=None) -> dict:
    """Plot the fabric at rest: mesh side and front views, and the camera depth image."""
    plt = _plt()
    cell = SimCell('A', CASE1, seed=0, physics=physics)
    cell.step_to(0.5, START)
    x = cell.sheet.x
    cloud = cell.render_cloud()
    state = cell.true_obb()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5))
    axes[0].plot(x[..., 0], x[..., 2], 'k.', ms=2)
    axes[0].set(title='side view (x-z)', xlabel='x [m]', ylabel='z [m]', aspect='equal',
                xlim=(x[..., 0].mean() - 0.1, x[..., 0].mean() + 0.1))
    axes[1].plot(x[..., 1], x[..., 2], 'k.', ms=2)
    axes[1].set(title='front view (y-z)', xlabel='y [m]', aspect='equal')
    image = axes[2].imshow(cloud[..., 2], cmap='viridis')
    axes[2].set(title='camera depth (optical z) [m]; white: no return')
    fig.colorbar(image, ax=axes[2], shrink=0.8)
    fig.suptitle(f'fabric A at rest: theta = {np.degrees(state[6]):.1f} deg, '
                 f'thickness of its box {state[5] * 1e3:.1f} mm')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return {'rest_theta_deg': float(np.degrees(state[6])), 'rest_box_mm': (state[3:6] * 1e3)
            .round(1).tolist(), 'rest_valid_pixels': float(np.isfinite(cloud[..., 2]).mean())}


def swing_figure(path, physics=None) -> dict:
    """Plot theta and the lowest point along Table III case 1's trajectory, fabrics A-D, nominal."""
    plt = _plt()
    trajectory = make_trajectory(CASE1.paper_control)
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    numbers = {}
    for fabric in 'ABCD':
        result = run_trial(trajectory, None, 0, fabric, variation=0.0, camera=None,
                           render=False, physics=physics)
        t = np.array([f.time for f in result.frames]) - REST_TIME
        theta = np.degrees([f.obb[6] for f in result.frames])
        lowest = np.array([f.mesh[..., 2].min() - f.endpoint[2] for f in result.frames])
        rise = (lowest - lowest[0]) * 1e3
        axes[0].plot(t, theta, '.-', label=f'fabric {fabric}')
        axes[1].plot(t, rise, '.-', label=f'fabric {fabric}')
        peak = int(np.argmax(theta))
        numbers[fabric] = {'peak_tilt_deg': float(theta[peak] - 90), 'peak_time_s': float(t[peak]),
                           'peak_rise_mm': float(rise.max()),
                           'back_swing_deg': float(90 - theta[peak:].min())}
    for ax in axes:
        ax.axvline(float(trajectory.control_time), color='gray', ls=':', label='t_c')
        ax.axvline(trajectory.duration, color='gray', ls='--', label='t_g')
        ax.grid(alpha=0.3)
    axes[0].set(ylabel='theta_obb [deg]', title='swing along Table III case 1 '
                '(p_c = (50, 450, -940) mm), 13 Hz frames, nominal factors')
    axes[1].set(ylabel='lowest point rise vs endpoint [mm]', xlabel='time since motion start [s]')
    axes[0].legend(ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return numbers


def spread_figure(path, repeats=20, physics=None) -> dict:
    """Plot the observed d_min over `repeats` trials of a few trajectories past case 1."""
    plt = _plt()
    cell = SimCell('A', CASE1, 0, camera=None, physics=physics)
    mesh, boxes, labels, numbers = [], [], [], {}
    for x, z in SPREAD_CONTROLS:
        trajectory = make_trajectory((x, START[1], z))
        results = [run_trial(trajectory, seed=1000 + k, cell=cell, render=False)
                   for k in range(repeats)]
        d = np.array([r.min_distance for r in results]) * 1e3
        b = np.array([r.obb_min_distance for r in results]) * 1e3
        mesh.append(d)
        boxes.append(b)
        label = f'p_c=({x * 1e3:.0f}, {z * 1e3:.0f})'
        labels.append(label)
        numbers[label] = {'mesh_mean_mm': float(d.mean()), 'mesh_std_mm': float(d.std()),
                          'obb_mean_mm': float(b.mean()), 'obb_std_mm': float(b.std()),
                          'contacts': int(sum(r.contact for r in results))}
    fig, ax = plt.subplots(figsize=(8, 4.5))
    positions = np.arange(len(labels))
    ax.boxplot(mesh, positions=positions - 0.15, widths=0.25)
    ax.boxplot(boxes, positions=positions + 0.15, widths=0.25)
    for i, (d, b) in enumerate(zip(mesh, boxes, strict=True)):
        ax.plot(np.full(d.size, i - 0.15), d, 'g.', alpha=0.6)
        ax.plot(np.full(b.size, i + 0.15), b, 'c.', alpha=0.6)
    ax.set_xticks(positions, labels)
    ax.axhline(0, color='r', lw=0.8)
    ax.set(ylabel='observed d_min [mm]', title=f'{repeats} repeats each, case 1 obstacle: '
           'true mesh (green) and true OBBs (cyan)')
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return numbers


def swing_history(fabric='A', physics=None, rate=100.0, after=1.0):
    """Sample the tilt theta - 90 [deg] and the lowest point's rise [mm] along case 1.

    Nominal factors, no obstacle, at `rate` [Hz], until `after` [s] past the stop:
    (times since motion start [s], tilt, rise).
    """
    trajectory = make_trajectory(CASE1.paper_control)
    cell = SimCell(fabric, None, 0, variation=0.0, camera=None, endpoint=trajectory.start,
                   physics=physics)
    times = np.arange(-REST_TIME, trajectory.duration + after + 1e-9, 1.0 / rate)
    positions = trajectory.sample(times)[0]
    tilt, rise = [], []
    for t, p in zip(times, positions, strict=True):
        cell.step_to(t + REST_TIME, p)
        tilt.append(np.degrees(cell.true_obb()[6]) - 90.0)
        rise.append(cell.sheet.x[1:, :, 2].min() - p[2])
    rise = np.array(rise)
    return times, np.array(tilt), (rise - rise[0]) * 1e3


def physics_figure(path, models=('v1', 'v2')) -> dict:
    """Compare the cloth models' swing along case 1 (fabrics A and B): tilt and back-swing."""
    plt = _plt()
    trajectory = make_trajectory(CASE1.paper_control)
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    numbers = {}
    for fabric, color in (('A', 'C0'), ('B', 'C1')):
        for model, style in zip(models, ('--', '-'), strict=False):
            t, tilt, rise = swing_history(fabric, model)
            axes[0].plot(t, tilt, style, color=color, label=f'fabric {fabric}, {model}')
            axes[1].plot(t, rise, style, color=color, label=f'fabric {fabric}, {model}')
            peak = int(np.argmax(tilt))
            after = t >= trajectory.duration
            numbers[f'{fabric} {model}'] = {
                'peak_tilt_deg': float(tilt[peak]), 'peak_time_s': float(t[peak]),
                'tilt_at_t_c_deg': float(np.interp(trajectory.control_time, t, tilt)),
                'back_swing_deg': float(-tilt[after].min()),
                'back_swing_time_s': float(t[after][np.argmin(tilt[after])]),
                'peak_rise_mm': float(rise.max())}
    for ax in axes:
        ax.axvline(float(trajectory.control_time), color='gray', ls=':')
        ax.axvline(trajectory.duration, color='gray', ls='--')
        ax.axhline(0.0, color='k', lw=0.5)
        ax.grid(alpha=0.3)
    axes[0].set(ylabel='tilt theta - 90 [deg]')
    axes[0].set_title('case 1 (p_c = (50, 450, -940) mm), nominal: dashed v1 (no added mass), '
                      'solid v2; dotted t_c, dashed t_g', fontsize=9)
    axes[1].set(ylabel='lowest point rise vs endpoint [mm]', xlabel='time since motion start [s]')
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return numbers


def camera_figure(path, physics=None) -> dict:
    """Plot six camera frames along case 1's trajectory (optical z), partial frames marked."""
    plt = _plt()
    result = run_trial(make_trajectory(CASE1.paper_control), CASE1, seed=2, physics=physics)
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
    picks = np.linspace(0, len(result.frames) - 1, 6).round().astype(int)
    for ax, k in zip(axes.flat, picks, strict=True):
        frame = result.frames[k]
        ax.imshow(frame.cloud[..., 2], vmin=0.5, vmax=1.45)
        ax.set_title(f't = {frame.time:.2f} s, partial = {frame.partial}', fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle('camera frames along Table III case 1 (depth 0.5-1.45 m; white: no return)')
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return {'partial_frames': int(sum(f.partial for f in result.frames)),
            'frames': len(result.frames)}


def make_figures(out, repeats=20, physics=None, suffix='') -> dict:
    """Write every twin_*.png into `out` and return the numbers quoted in the docs.

    physics: the cloth model (None: the default); suffix: appended to the file names
    (twin_swing_v2.png), so figures of two models can stand side by side.
    """
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    numbers = {}
    for name, make in (('rest', rest_figure), ('swing', swing_figure),
                       ('camera', camera_figure)):
        numbers[name] = make(out / f'twin_{name}{suffix}.png', physics=physics)
    numbers['physics'] = physics_figure(out / 'twin_physics.png')
    begin = time.perf_counter()
    numbers['spread'] = spread_figure(out / f'twin_spread{suffix}.png', repeats, physics)
    numbers['spread_wall_s'] = time.perf_counter() - begin
    return json.loads(json.dumps(numbers))
