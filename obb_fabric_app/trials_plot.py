"""A plot like the paper's Fig. 10: observed d_min per plan (box plot) and the predicted d_min."""

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


def plot_trials(report: dict, path) -> None:
    """Write the box plot of observed d_min [mm] per case and margin, predicted as hexagons."""
    rows = [r for r in report['results'] if r['observed_d_min']]
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(rows) + 2), 4.5))
    data = [[d * 1000 for d in r['observed_d_min']] for r in rows]
    positions = range(1, len(rows) + 1)
    ax.boxplot(data, positions=positions, widths=0.5, showfliers=False)
    for i, r in zip(positions, rows, strict=True):
        ax.scatter([i] * len(data[i - 1]), data[i - 1], s=10, color='tab:green', alpha=0.6,
                   label='observed' if i == 1 else None)
        naive = r.get('kind') == 'naive'
        ax.scatter([i], [r['predicted_d_min'] * 1000], marker='h', s=80,
                   color='lightgray' if naive else 'cyan', edgecolor='k',
                   label=('predicted (naive path)' if naive else 'predicted')
                   if not any((q.get('kind') == 'naive') == naive for q in rows[:i - 1]) else None)
        if r['collisions']:
            ax.annotate(f"{r['collisions']} coll.", (i, 0), color='red', ha='center',
                        va='bottom', fontsize=8)
    ax.axhline(0, color='red', lw=0.8)
    ax.set_xticks(list(positions))
    ax.set_xticklabels([f"{r['case'].replace(' + ', chr(10))}\n{r.get('kind', '')}, "
                        f"d*={r['margin'] * 1000:.1f}" for r in rows], fontsize=7, rotation=30,
                       ha='right')
    ax.set_ylabel('minimum distance d_min [mm]')
    runs = sorted({len(r['observed_d_min']) for r in rows})
    ax.set_title(f"Observed ({'/'.join(map(str, runs))} executions per plan) and predicted d_min")
    ax.legend(loc='upper right')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
