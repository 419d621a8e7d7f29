# %% [markdown]
# # Annealing analysis
# Per-chain curves of a run directory: best energy, temperature and restarts against iteration,
# one colour per objective setting. Set `SPIDER_RUN` to the run directory.

# %%
import sys
from pathlib import Path

sys.path.insert(0, str(Path("notebooks").resolve()))
import matplotlib.pyplot as plt
import numpy as np
from _common import RUN, load_config, save

config = load_config()
history = np.load(RUN / "history.npz")
labels = np.array(config["chain_labels"])
settings = list(dict.fromkeys(labels))
iteration = history["iteration"][:, 0]
print(f"{RUN}: {len(labels)} chains, {len(settings)} settings, {iteration[-1]} iterations")

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 4))
for k, setting in enumerate(settings):
    chains = np.flatnonzero(labels == setting)
    color = f"C{k}"
    best = history["best_energy"][:, chains]
    axes[0].plot(iteration, np.median(best, axis=1), color=color, label=setting)
    axes[0].fill_between(iteration, np.quantile(best, 0.1, axis=1), np.quantile(best, 0.9, axis=1), color=color, alpha=0.2)
    axes[1].semilogy(iteration, np.median(history["temperature"][:, chains], axis=1), color=color)
    axes[2].plot(iteration, np.mean(history["restarts"][:, chains], axis=1), color=color)
axes[0].set(xlabel="iteration", ylabel="best E (median, 10-90%)", title="best energy")
axes[1].set(xlabel="iteration", ylabel="T (median)", title="temperature")
axes[2].set(xlabel="iteration", ylabel="mean reverts per chain", title="rejection-ratio restarts")
axes[0].legend(fontsize=8)
print(save(fig, "annealing"))

# %%
final = history["best_energy"][-1]
for setting in settings:
    chains = labels == setting
    print(f"{setting:>16}: best E {final[chains].min():.4g}, median {np.median(final[chains]):.4g}, "
          f"acceptance in last chunk {history['acceptance_ratio'][-1, chains].mean():.3f}")
