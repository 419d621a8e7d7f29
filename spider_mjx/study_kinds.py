"""The kinds of study, one class each: which runs a study makes (``runs``, through a ``studies.Study``), what its
table shows (``columns``) and its figure (``figure``, drawn by ``viz.plots``), what makes its cases (``case_keys``)
and which run they are compared with (``baseline``)."""

from __future__ import annotations

from spider_mjx import objective
from spider_mjx.tables import Column
from spider_mjx.viz import plots


def reached(budgets: list[dict], target: float) -> dict | None:
    """The first validated budget at or above ``target`` BL/s (None if none)."""
    return next((b for b in budgets if speed(b) >= target), None)


def speed(budget: dict) -> float:
    return budget["validated_speed_body_lengths_per_s"]


class StudyKind:
    """What every kind of study says of itself; a kind overrides what differs and gives ``columns``, ``runs`` and
    ``figure``."""

    name: str
    case_keys: frozenset
    """The model settings that make its cases (a case may also give any other model setting)."""
    baseline: str | None = None
    """The run every case is compared with (None: none)."""
    default_preset: str | None = None
    """The objective preset unless the config gives one (None: the model's)."""
    needs_start_poses = False
    """Whether its model must start in other poses than upright."""
    validates_budgets = True
    """Whether the best chains are validated at every budget (righting is judged from the run's best tables)."""
    takes_repertoire = False
    """Whether a ``repertoire`` key adds an arm started from a repertoire's pick."""

    def columns_of(self, config) -> list:
        """The table's columns for ``config``."""
        return self.columns


class DamageStudy(StudyKind):
    """An ``intact`` run, then for every case a run from scratch, one warm-started from the intact run's best tables
    and, with a ``repertoire``, one started from the repertoire's gait that suits the damaged body best (its one
    batched evaluation of every gait counted in its evaluations); per case the evaluations and wall time until the
    validated speed regained ``recovery_fraction`` of the intact one."""

    name = "damage"
    takes_repertoire = True
    case_keys = frozenset({"disabled_legs", "leg_loss"})
    baseline = "intact"
    columns = [Column("case"), Column("intact_speed_body_lengths_per_s", "intact BL/s", "{:.2f}"),
               Column("target_speed_body_lengths_per_s", "target BL/s", "{:.2f}"),
               Column("damaged_start_speed_body_lengths_per_s", "intact gait damaged", "{:.2f}"),
               Column("scratch_final_speed_body_lengths_per_s", "scratch final", "{:.2f}"),
               Column("scratch_evaluations_to_target", "scratch evals to target", "{:d}"),
               Column("scratch_wall_time_to_target_s", "scratch s", "{:.1f}"),
               Column("warm_final_speed_body_lengths_per_s", "warm final", "{:.2f}"),
               Column("warm_evaluations_to_target", "warm evals to target", "{:d}"),
               Column("warm_wall_time_to_target_s", "warm s", "{:.1f}")]
    repertoire_columns = [Column("repertoire_pick", "repertoire pick"),
                          Column("repertoire_start_speed_body_lengths_per_s", "pick BL/s", "{:.2f}"),
                          Column("repertoire_final_speed_body_lengths_per_s", "repertoire final", "{:.2f}"),
                          Column("repertoire_evaluations_to_target", "repertoire evals to target", "{:d}"),
                          Column("warm_speed_at_1088_body_lengths_per_s", "warm BL/s at 1,088 evals", "{:.2f}")]
    WARM_BUDGET = 1088
    """The evaluations at which the warm start is compared with the repertoire's pick (the goal of #61: where the
    point-mass warm start regains 80% of its intact speed)."""

    def columns_of(self, config) -> list:
        """The columns, and the repertoire arm's where the study has one."""
        return self.columns + (self.repertoire_columns if config.repertoire else [])

    def runs(self, study) -> tuple[list[dict], list[dict]]:
        config = study.config
        intact = study.run(self.baseline, None)
        results, rows = [intact], []
        target = config.recovery_fraction * speed(intact["budgets"][-1])
        for i, case in enumerate(config.cases):
            scratch = study.run(f"case{i}-scratch", case)
            warm = study.run(f"case{i}-warm", case, init_from=study.out / self.baseline)
            arms = [("scratch", scratch, 0), ("warm", warm, 0)]
            if config.repertoire:
                picked = study.run(f"case{i}-repertoire", case, from_repertoire=True)
                arms.append(("repertoire", picked, picked["repertoire_pick"]["evaluations"]))
            results += [arm for _, arm, _ in arms]
            row = {"case": case.name, "intact_speed_body_lengths_per_s": speed(intact["budgets"][-1]),
                   "target_speed_body_lengths_per_s": target,
                   "damaged_start_speed_body_lengths_per_s": speed(warm["budgets"][0])}
            for kind, result, spent in arms:
                hit = reached(result["budgets"], target)
                row[f"{kind}_final_speed_body_lengths_per_s"] = speed(result["budgets"][-1])
                row[f"{kind}_evaluations_to_target"] = None if hit is None else hit["evaluations"] + spent
                row[f"{kind}_wall_time_to_target_s"] = None if hit is None else hit["wall_time_s"]
            if config.repertoire:
                pick = picked["repertoire_pick"]
                row["repertoire_pick"] = f"{pick['condition']} cell {pick['cell']}"
                row["repertoire_start_speed_body_lengths_per_s"] = speed(picked["budgets"][0])
                within = [b for b in warm["budgets"] if b["evaluations"] <= self.WARM_BUDGET]
                row["warm_speed_at_1088_body_lengths_per_s"] = speed(within[-1]) if within else None
            rows.append(row)
        return results, rows

    def figure(self, config, results: list[dict], rows: list[dict]) -> bytes:
        def curve(result, label, colour, line):
            return {"evaluations": [b["evaluations"] for b in result["budgets"]],
                    "speed": [speed(b) for b in result["budgets"]], "label": label, "colour": colour, "line": line}

        curves = [curve(results[0], self.baseline, "k", "o-")]
        arms = 3 if config.repertoire else 2
        for i, case in enumerate(config.cases):
            curves += [curve(results[1 + arms * i], f"{case.name}, from scratch", f"C{i}", "o--"),
                       curve(results[2 + arms * i], f"{case.name}, warm start", f"C{i}", "o-")]
            if config.repertoire:
                curves.append(curve(results[3 + arms * i], f"{case.name}, from the repertoire", f"C{i}", "s:"))
        return plots.recovery_png(title(config), curves, rows[0]["target_speed_body_lengths_per_s"],
                                  f"target: {config.recovery_fraction:.0%} of intact", speed_label(config))


class RightingStudy(StudyKind):
    """One run per case (a start pose, and any morphology of the robot) with the ``righting`` objective; per run the
    share of chains whose best table rights the body within the scored window, their median time to right, the share
    that stays upright afterwards, the same over ``validate_s``, from how many of the validation's four starts the
    best table rights in MuJoCo C, and how far the robot departs from the paper's."""

    name = "righting"
    case_keys = frozenset({"start_pose", "start_pose_seed"})
    default_preset = "righting"
    needs_start_poses = True
    validates_budgets = False
    columns = [Column("case"), Column("chains", "chains", "{:d}"), Column("righted_fraction", "righted", "{:.2f}"),
               Column("median_time_to_right_s", "median s to right", "{:.2f}"),
               Column("stays_upright_fraction", "stays upright", "{:.2f}"),
               Column("most_upright", "most upright", "{:.2f}"),
               Column("validated_righted_fraction", "righted (validated)", "{:.2f}"),
               Column("validated_stays_upright_fraction", "stays upright (validated)", "{:.2f}"),
               Column("starts_righted", "best: starts righted in MuJoCo C (of 4)", "{:d}"),
               Column("departure", "robot"), Column("largest_change", "largest change", "{:.0%}"),
               Column("wall_time_s", "wall s", "{:.0f}")]

    def runs(self, study) -> tuple[list[dict], list[dict]]:
        results, rows = [], []
        for i, case in enumerate(study.config.cases):
            result = study.run(f"case{i}", case)
            results.append(result)
            r = result["righting"] = study.righting(result, case)
            rows.append({"case": case.name, "chains": study.config.run.chains, **r["scored"],
                         **{f"validated_{k}": v for k, v in r["validated"].items()},
                         **{k: r[k] for k in ("starts_righted", "departure", "largest_change")},
                         "wall_time_s": result["summary"]["wall_time_s"]})
        return results, rows

    def figure(self, config, results: list[dict], rows: list[dict]) -> bytes:
        return plots.righting_png(title(config), [c.name for c in config.cases],
                                  [r["righting"]["highest_up"] for r in results], objective.UPRIGHT_MIN)


class TerrainStudy(StudyKind):
    """A ``flat`` run, then one run on every case's terrain; per terrain the validated speed of the gait learned on
    flat ground and of the one learned on that terrain."""

    name = "terrain"
    case_keys = frozenset({"terrain"})
    baseline = "flat"
    columns = [Column("terrain"), Column("case"),
               Column("flat_gait_speed_body_lengths_per_s", "flat gait BL/s", "{:.2f}"),
               Column("flat_gait_straight", "straight"),
               Column("own_gait_speed_body_lengths_per_s", "own gait BL/s", "{:.2f}"),
               Column("own_gait_straight", "straight")]

    def runs(self, study) -> tuple[list[dict], list[dict]]:
        config = study.config
        flat = study.run(self.baseline, None)
        last = flat["budgets"][-1]
        results = [flat]
        rows = [{"terrain": self.baseline, "case": self.baseline, "flat_gait_speed_body_lengths_per_s": speed(last),
                 "flat_gait_straight": last["straight"], "own_gait_speed_body_lengths_per_s": speed(last),
                 "own_gait_straight": last["straight"]}]
        for i, case in enumerate(config.cases):
            own = study.run(f"case{i}", case)
            results.append(own)
            elsewhere = study.validated_elsewhere(flat, config.model_for(case, study.backend))
            rows.append({"terrain": case.settings.get("terrain", self.baseline), "case": case.name,
                         "flat_gait_speed_body_lengths_per_s": speed(elsewhere),
                         "flat_gait_straight": elsewhere["straight"],
                         "own_gait_speed_body_lengths_per_s": speed(own["budgets"][-1]),
                         "own_gait_straight": own["budgets"][-1]["straight"]})
        return results, rows

    def figure(self, config, results: list[dict], rows: list[dict]) -> bytes:
        return plots.paired_bars_png(title(config), [r["case"] for r in rows],
                                     [r["flat_gait_speed_body_lengths_per_s"] for r in rows],
                                     [r["own_gait_speed_body_lengths_per_s"] for r in rows],
                                     ("gait learned on flat", "gait learned on that terrain"), speed_label(config))


KINDS = {kind.name: kind for kind in (DamageStudy(), RightingStudy(), TerrainStudy())}
"""Every kind of study by its name (a config's ``study``)."""
STUDIES = tuple(KINDS)
RESERVED_NAMES = {kind.baseline for kind in KINDS.values() if kind.baseline}
"""Names of the baseline runs, which no case may take."""


def title(config) -> str:
    return f"{config.study} study, {config.run.model} spider, {config.run.chains} chains"


def speed_label(config) -> str:
    return f"validated speed over {config.validation.validate_s:g} s (BL/s)"
