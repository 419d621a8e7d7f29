# %% [markdown]
# # Sweep analysis
# The tidy table of a sweep (`sweep.csv`, one row per objective setting) with bar charts of
# speed, energy, roughness and body height, and speed against energy. Set `SPIDER_RUN`.

# %%
import sys
from pathlib import Path

sys.path.insert(0, str(Path("notebooks").resolve()))
import matplotlib.pyplot as plt
import pandas as pd
from _common import RUN, load_config, save

config = load_config()
table = pd.read_csv(RUN / "sweep.csv")
print(table[["setting", "best_E", "speed_body_lengths_per_s", "energy_J", "roughness", "height_mean_m",
             "lateral_drift_m", "heading_change_rad", "airborne_fraction", "duty_factor", "gait"]].to_string(index=False))

# %%
columns = [("speed_body_lengths_per_s", "speed (body lengths/s)"), ("energy_J", "energy (J)"),
           ("roughness", "roughness Eu"), ("height_mean_m", "body height (m)")]
fig, axes = plt.subplots(1, len(columns) + 1, figsize=(18, 3.6))
for ax, (column, title) in zip(axes, columns):
    ax.bar(table["setting"], table[column], color=[f"C{i}" for i in range(len(table))])
    ax.set_title(title)
    ax.tick_params(axis="x", rotation=45)
axes[-1].scatter(table["energy_J"], table["speed_body_lengths_per_s"], c=[f"C{i}" for i in range(len(table))])
for _, row in table.iterrows():
    axes[-1].annotate(row["setting"], (row["energy_J"], row["speed_body_lengths_per_s"]), fontsize=7)
axes[-1].set(xlabel="energy (J)", ylabel="speed (BL/s)", title="speed against energy")
print(save(fig, "sweep"))
