# %% [markdown]
# # Gait analysis
# Replays the best chain of every setting of a run directory: footfall (Hildebrand) diagrams of
# its feet and top-view paths of its cephalothorax. Set `SPIDER_RUN`.

# %%
import sys
from pathlib import Path

sys.path.insert(0, str(Path("notebooks").resolve()))
import matplotlib.pyplot as plt
import numpy as np
from _common import FIGURES, RUN, load_config, save

from spider_mjx import gait, models
from spider_mjx.viz import plots

config = load_config()
replay_on_the_cpu = {"backend": "mujoco"} if "backend" in config["model_config"] else {}  # the rigid spider's
model = models.load_saved(config, **replay_on_the_cpu)
saved = np.load(RUN / "best_controls.npz")
labels = np.array(config["chain_labels"])
settings = list(dict.fromkeys(labels))
best = {s: int(np.flatnonzero(labels == s)[np.argmin(saved["best_energy"][labels == s])]) for s in settings}
records = {s: model.trajectory(saved["controls"][c]) for s, c in best.items()}

# %%
panels = [{"title": setting, "contact": records[setting].foot_contact[records[setting].scored],
           "time_s": records[setting].time_s[records[setting].scored], "legs": model.legs}
          for setting in settings]
footfall = FIGURES / f"{RUN.name}_footfall.png"
footfall.write_bytes(plots.footfall_png(panels))
print(footfall)

# %%
fig, ax = plt.subplots(figsize=(6, 5))
for k, setting in enumerate(settings):
    path = records[setting].body_position_m
    ax.plot(path[:, 0], path[:, 1], color=f"C{k}", label=setting)
ax.set(xlabel="x (m, forward)", ylabel="y (m)", title="cephalothorax paths (top view)")
ax.axis("equal")
ax.legend(fontsize=8)
print(save(fig, "paths"))

# %%
for setting in settings:
    contact = records[setting].foot_contact[records[setting].scored]
    print(setting, "phase offsets (cycles, relative to L1):", np.round(gait.phase_offsets(contact), 2))
