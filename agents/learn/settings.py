"""The settings of a training run and of the Table II analogue: plain dataclasses, no torch (the CLI reads them)."""

from __future__ import annotations

from dataclasses import dataclass

from agents.learn import ALGORITHM_NAMES
from agents.obs_filter import ObservationFilter
from agents.policy_file import STREAM_RULES
from simhub.config import ModelConfig, TaskConfig
from simhub.errors import ShoalError, require_choice, require_non_negative, require_positive
from simhub.formation import DEFAULT_RADIUS_CM, validate_n_fish

STREAM_RULE_NAMES = tuple(STREAM_RULES)
TEACHER_CLOSE_TEACHES = ("action", "speed")
"""What a crowded agent may be taught (agents.learn.value_based.ValueConfig.teacher_close_teaches)."""
TEACHER_IN_FORMATION = ("nothing", "speed")
"""What an agent in formation may be taught (agents.learn.value_based.ValueConfig.teacher_in_formation)."""
TEACHER_MARGIN_RULES = ("flat", "ordinal")
"""How the teacher's margin grows with the distance between an action and the law's
(agents.learn.value_based.ValueConfig.teacher_margin_rule)."""
MERGE_SCREENS = ("candidates", "whole")
"""What the merge's screens judge (TrainSettings.merge_screen)."""
MIXED_FISH = 5
"""The recipe's second pool size: 3- and 5-fish rounds in turn (docs/learning.md, "Mixed rounds")."""
RECIPE_ENSEMBLE = 2
"""C2VDN's recipe trains this many members side by side, merged into one policy file (docs/learning.md, "One
command"; since 2026-12-24 each taught in a second stage, the merge screened for lost fish)."""
TEACH_FRACTION = 0.2727
"""Each member of the recipe's ensemble trains this fraction of `episodes` more in its taught stage (4,608 of the
recipe's 16,896: three of its evaluations)."""
WHOLE_TEAM_ALGORITHMS = ("maddpg",)
"""Algorithms with a network over all n_fish at once (MADDPG's centralised critic): no mixed rounds."""
VALUE_BASED_ALGORITHMS = ("c2vdn", "vdn", "dqn")
"""Algorithms with a Q network per agent (agents.learn.value_based): the teacher term is theirs."""


@dataclass(frozen=True)
class TrainSettings:
    """One training run. The defaults are the recipe of docs/learning.md ("The training recipe")."""

    algo: str = "c2vdn"
    """Algorithm name (agents.learn.ALGORITHM_NAMES)."""
    n_fish: int = 3
    """Agents trained together (the paper: 3)."""
    mixed_fish: int | tuple[int, ...] | None = None
    """Rounds alternate between n_fish and this many fish (a list: n_fish, then each count in turn); a pool of
    another count than the streams runs every fish through every stream, averaged (the 'mean' stream rule).
    0: every episode has n_fish fish. None: MIXED_FISH for the algorithms whose networks see one fish at a time,
    0 for maddpg (its critic sees exactly n_fish)."""
    episodes: int = 16_896
    """Training episodes of 300 steps, 64 at a time (the paper: 1500; exploration decays over the first sixth); the
    recipe's 264 rounds end on its eleventh evaluation."""
    time_budget_s: float = 3150.0
    """A cap, checked after each round (so at least one runs): stop after this much wall time, evaluations included,
    if the episodes are not done (0: none). C2VDN's recipe (two members side by side, each taught after) took 13
    minutes on the 2-core host of 2026-12-24 (docs/learning.md, "A recipe in 15 minutes"); the cap is for slower
    hours of a shared host (the longer recipe of 2026-12-22 needed about this)."""
    seed: int = 0
    """Seed of the pool, the networks and exploration."""
    n_envs: int = 64
    """Episodes rolled out at once in the batched pool."""
    episode_steps: int = 300
    """Steps per training episode (the paper: 300)."""
    action_repeat: int = 4
    """Each training decision holds its action this many steps (its rewards summed, discounted per step), so
    one decision moves a fish enough to tell actions apart; the deployed policy still answers every step."""
    slot_sampling: str = "random_arcs"
    """Formation drawn per episode: 'random_arcs' (so a 3-fish policy meets the spacings of 4 to 30) or 'fixed'."""
    min_arc_deg: float = 30.0
    """Smallest arc between slots in the random-arc episodes, degrees."""
    pair_arcs_fraction: float = 0.5
    """Fraction of episodes with arcs (a, a, 360 - 2a): a fish with two close neighbours (simhub.TaskConfig)."""
    pair_arc_deg: tuple[float, float] = (10.0, 60.0)
    """Range of a in those episodes, degrees (30 fish on R_C = 90 are 12 degrees apart)."""
    wide_start_fraction: float = 0.3
    """Fraction of fish starting far off the circle with any heading (out of reach of the traction circle)."""
    wide_offset_cm: float = 60.0
    """Those fish start with d_i ~ U(-wide_offset_cm, wide_offset_cm)."""
    bunched_start_fraction: float = 0.3
    """Fraction of episodes whose fish start bunched in one sector of 5 to 60 degrees (crowded starts)."""
    unordered_start_fraction: float = 0.0
    """Fraction of episodes whose fish start in any cyclic order, not their slots' (they must pass to recover)."""
    reward_neighbours: str = "same"
    """Whose gaps the reward counts (simhub.TaskConfig): 'same' as the observation's, or 'ring' (slot neighbours)."""
    neighbours: str = "nearest"
    """Whom each fish observes (simhub.TaskConfig): 'nearest', the two closest fish (the paper), or 'ring', its
    slot neighbours ahead and behind (a documented variant; the policy file records it and evaluation follows it)."""
    dynamics: str = "table"
    """Fish model dynamics: 'table', 'cpg', 'reference', 'reference-b' or 'learned:MODEL' (simhub.dynamics)."""
    motion_noise_direction: str = "uniform"
    """e_M's reading (simhub.ModelConfig): 'uniform' in the plane, or 'along_heading'."""
    reward_from: str = "true"
    """Reward from true poses ('true': the simulator knows them) or the fish's observation ('observed', the paper)."""
    tracking_weight: float = 8.0
    """w of the circle-distance term of the reward, r_i = -w |d_i| - sum |gap| (the paper: 1; docs/learning.md)."""
    proximity_weight: float = 0.0
    """c of the crowding term: a neighbour closer than min(proximity_cm, d_hat_ij) costs c per cm more (0: off)."""
    proximity_cm: float = 14.0
    """Distance under which a neighbour costs the crowding term, cm (near-collisions are counted under 10)."""
    gap_huber_cm: float = 0.0
    """delta of the Huber gap term: gap errors within delta cost g^2 / (2 delta), beyond |g| - delta / 2
    (simhub.TaskConfig; 0: the paper's |g|)."""
    gap_dead_band_cm: float = 0.0
    """b of a dead band in the gap term: gap errors within b cost nothing, beyond |g| - b (TaskConfig; 0: none)."""
    effort_weight: float = 0.0
    """k of the effort term: the low and the high speed level cost k cm of reward a step (simhub.TaskConfig; 0: off)."""
    stream_rule: str = "mean"
    """How fish use the per-agent streams in the exported policy: 'mean' of the streams or 'mod' (i mod 3)."""
    select_every: int = 24
    """Rounds of n_envs episodes between greedy evaluations on the selection seeds; the best is exported."""
    select_collision_cm2: float = 2.0
    """What each steady near-collision onset per episode adds to an evaluation's score, cm^2 (0: errors only)."""
    select_seed: int = 30_000
    """First seed of those evaluations: kept apart from every seed a result is reported on."""
    select_episodes: int = 12
    """Episodes per case of each evaluation (agents.learn.greedy_eval.SELECTION_CASES), at least."""
    select_fish_episodes: int = 0
    """Fish-episodes per case, at least: a case of n fish runs max(select_episodes, ceil(this / n)) episodes, so
    the rare break-ups of small teams (a swapped pair at 4 fish) are seen as often as those of large ones (0: off;
    192 measured, docs/learning.md: every checkpoint of a run swaps about as often, so it chose no better one)."""
    select_steps: int = 1000
    """Steps per episode of each evaluation (its second half is the steady window)."""
    obs_smoothing: float = 1.0
    """On-board filter (agents.obs_filter): 1.0 = raw observations; below 1, exponential smoothing."""
    checkpoint_every: int = 10
    """Rounds of n_envs episodes between checkpoints."""
    ensemble: int | None = None
    """Independently trained networks (seeds seed * ensemble + k) merged into one policy file whose fish average
    all of their streams (agents.learn.ensemble): trained side by side, one a core, within the time budget.
    None: the recipe's (`members`): RECIPE_ENSEMBLE for c2vdn under the 'mean' rule and without init_from, else 1."""
    ensemble_teachers: tuple[float, ...] = ()
    """Member k's teacher_weight (the value-based hyperparameter; docs/learning.md, "A teacher"), one per member, so
    that taught and untaught members can be merged; empty: every member takes the run's own."""
    teach_episodes: int = 0
    """A taught second stage: after the first (its episodes or its share of the time budget) this many episodes
    more, from the first stage's last networks and optimiser, with the classical controller as demonstrator
    (teacher_weight = teach_weight, teacher_gate_cm = teach_gate_cm) and exploration restarting at teach_epsilon;
    its own greedy evaluations choose the exported policy (agents.learn.stages; docs/learning.md, "A teacher").
    The time budget is split between the stages in proportion to their episodes. 0: one stage."""
    teach_weight: float = 1.0
    """The second stage's teacher_weight (lambda of the large-margin term)."""
    teach_gate_cm: float = 8.0
    """The second stage's teacher_gate_cm: only agents whose observed gap error exceeds this are taught, cm."""
    teach_close_cm: float = 0.0
    """The second stage's teacher_close_cm: agents that observe a neighbour closer than this are taught too, cm
    (0: off, the recipe's: 18 cm lowered 30-fish near-collisions on two bases of four and raised their err_t;
    docs/learning.md, "Near-collisions in a crowded ring")."""
    teach_close_teaches: str = "action"
    """The second stage's teacher_close_teaches: what those crowded agents are taught, 'action' or 'speed'."""
    teach_in_formation: str = "nothing"
    """The second stage's teacher_in_formation: what agents within the gate are taught, 'nothing' or the classical
    controller's 'speed' level (docs/learning.md, "The speed in formation")."""
    teach_margin_rule: str = "ordinal"
    """The second stage's teacher_margin_rule: the large-margin term's m for every other action ('flat', DQfD's) or m
    per speed level between an action and the law's ('ordinal'; docs/learning.md, "The teacher's margin and the
    middle level")."""
    teach_epsilon: float = 0.1
    """The second stage's epsilon_start (it decays to epsilon_end over a sixth of its episodes, as the first's)."""
    teach_action_repeat: int | None = None
    """The second stage's action_repeat: steps each of its training decisions holds its action (None: the run's
    own, 4, the recipe's). At 2 the taught stage learns values closer to the deployed policy's every-step decisions:
    its 30-fish near-collisions fell 17-18% on two bases, but end to end (seeds 9 and 10) its err_t rose above the
    classical controller's in more cases (7 and 8 of 12 means at or below it on the selection seeds, against 11 and
    10 at 4), so the recipe keeps 4 (docs/learning.md, "Near-collisions and the control rate"); its decisions, and
    so its time, double."""
    teach_bunched_start_fraction: float | None = None
    """The second stage's bunched_start_fraction: the share of its episodes that start bunched in one sector, where
    the classical controller demonstrates how a crowded start is ordered (None: the run's own, 0.3;
    docs/learning.md, "Bunched starts in the taught stage")."""
    ensemble_teach_episodes: tuple[int, ...] | None = None
    """Member k's teach_episodes, one per member (taught and untaught members merged into one file); empty: every
    member takes the run's own. None: the recipe's (`teach_plan`): every member of c2vdn's ensemble taught for
    TEACH_FRACTION of `episodes`, when it trains more than one; else as empty."""
    merge_first_stages: bool = True
    """An ensemble's merge also takes each taught member's first-stage policy (more precise, sometimes with a
    lost fish) when the lost-fish screen finds none: the merge is every candidate the screen passes
    (agents.learn.ensemble.screened_merge; docs/learning.md, "Every member taught, and the screened merge").
    False: the taught policies alone, unscreened."""
    merge_screen: str = "candidates"
    """What the screens judge: each 'candidates' alone (a first stage joins the merge only if it passes them), or
    first the 'whole' merge of every candidate, kept if it passes both screens (no lost fish; no more
    near-collisions than the classical controller), else the candidates one by one (docs/learning.md, "Screening the
    whole merge")."""
    screen_episodes: int = 400
    """The lost-fish screen: 4-fish, R_C = 80 episodes of SCREEN_STEPS from select_seed + SCREEN_SEED_OFFSET
    (0: no screen, every candidate merged)."""
    crowd_screen_episodes: int = 30
    """The near-collision screen: 30-fish, R_C = 90 episodes of SCREEN_STEPS from select_seed +
    CROWD_SCREEN_SEED_OFFSET; a first-stage policy joins the merge only with no more steady near-collisions there
    than the classical controller on the same episodes (0: no such screen)."""
    init_from: str | None = None
    """Start from another run's checkpoint.pt (networks and optimisers) or a policy file, by path or shipped name
    (networks only; same algo and fish), e.g. to fine-tune a Table-I policy in a fitted F_s or the shipped default
    under other starts; episodes, exploration and the log start afresh."""

    @property
    def mixed_counts(self) -> tuple[int, ...]:
        """The fish counts of the rounds besides n_fish's (empty: every round has n_fish fish)."""
        if isinstance(self.mixed_fish, tuple):
            return self.mixed_fish
        return (self.mixed_fish,) if self.mixed_fish else ()

    def __post_init__(self) -> None:
        require_choice("algo", self.algo, ALGORITHM_NAMES)
        require_choice("stream_rule", self.stream_rule, STREAM_RULE_NAMES)
        validate_n_fish(self.n_fish)
        if self.mixed_fish is None:
            default = 0 if self.algo in WHOLE_TEAM_ALGORITHMS else MIXED_FISH
            object.__setattr__(self, "mixed_fish", default)
        if self.mixed_fish and self.algo in WHOLE_TEAM_ALGORITHMS:
            raise ShoalError(
                f"mixed_fish={self.mixed_fish}: {self.algo}'s critic sees exactly n_fish fish; give mixed_fish=0"
            )
        if isinstance(self.mixed_fish, list | tuple):
            object.__setattr__(self, "mixed_fish", tuple(self.mixed_fish))
        for count in self.mixed_counts:
            try:
                validate_n_fish(count)
            except ShoalError as e:
                raise ShoalError(f"mixed_fish: {e} (0: every episode has n_fish fish)") from None
        repeats = ("action_repeat",) if self.teach_action_repeat is None else ("action_repeat", "teach_action_repeat")
        for name in ("episodes", "n_envs", "checkpoint_every", "episode_steps", "select_episodes", "select_steps",
                     "ensemble", *repeats):  # fmt: skip
            value = self.members if name == "ensemble" else getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ShoalError(f"{name} must be an integer >= 1, got {value!r}")
        for name in repeats:  # a training decision holds its action this many steps: whole decisions per episode
            if self.episode_steps % getattr(self, name):
                raise ShoalError(f"episode_steps ({self.episode_steps}) must be a multiple of {name} "
                                 f"({getattr(self, name)})")  # fmt: skip
        if isinstance(self.ensemble_teachers, list | tuple):
            object.__setattr__(self, "ensemble_teachers", tuple(float(w) for w in self.ensemble_teachers))
        if self.ensemble_teachers and len(self.ensemble_teachers) != self.members:
            raise ShoalError(f"ensemble_teachers needs one teacher_weight per member ({self.members}), "
                             f"got {list(self.ensemble_teachers)}")  # fmt: skip
        if self.ensemble_teachers and self.algo not in VALUE_BASED_ALGORITHMS:
            raise ShoalError(f"ensemble_teachers: {self.algo} has no teacher term (value-based algorithms only: "
                             f"{', '.join(VALUE_BASED_ALGORITHMS)})")  # fmt: skip
        for w in self.ensemble_teachers:
            require_non_negative("ensemble_teachers", w)
        if isinstance(self.ensemble_teach_episodes, list | tuple):
            object.__setattr__(self, "ensemble_teach_episodes", tuple(self.ensemble_teach_episodes))
        if self.ensemble_teach_episodes and len(self.ensemble_teach_episodes) != self.members:
            raise ShoalError(f"ensemble_teach_episodes needs one teach_episodes per member ({self.members}), "
                             f"got {list(self.ensemble_teach_episodes)}")  # fmt: skip
        for name, value in (("teach_episodes", self.teach_episodes),
                            *(("ensemble_teach_episodes", v) for v in self.ensemble_teach_episodes or ())):  # fmt: skip
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ShoalError(f"{name} must be an integer >= 0, got {value!r}")
        if self.taught and self.algo not in VALUE_BASED_ALGORITHMS:
            raise ShoalError(f"teach_episodes: {self.algo} has no teacher term (value-based algorithms only: "
                             f"{', '.join(VALUE_BASED_ALGORITHMS)})")  # fmt: skip
        require_non_negative("teach_weight", self.teach_weight)
        require_non_negative("teach_gate_cm", self.teach_gate_cm)
        require_non_negative("teach_close_cm", self.teach_close_cm)
        require_choice("teach_close_teaches", self.teach_close_teaches, TEACHER_CLOSE_TEACHES)
        require_choice("teach_in_formation", self.teach_in_formation, TEACHER_IN_FORMATION)
        require_choice("teach_margin_rule", self.teach_margin_rule, TEACHER_MARGIN_RULES)
        require_choice("merge_screen", self.merge_screen, MERGE_SCREENS)
        bunched = self.teach_bunched_start_fraction
        if bunched is not None and (isinstance(bunched, bool) or not 0.0 <= bunched <= 1.0):
            raise ShoalError(f"teach_bunched_start_fraction must be in [0, 1] (None: the run's own), got {bunched!r}")
        if not 0.0 <= self.teach_epsilon <= 1.0:
            raise ShoalError(f"teach_epsilon must be in [0, 1], got {self.teach_epsilon!r}")
        if self.members > 1 and self.stream_rule != "mean":
            raise ShoalError(f"ensemble={self.members} averages the members' streams: it needs stream_rule 'mean', "
                             f"got {self.stream_rule!r}")  # fmt: skip
        for name in ("select_every", "select_seed", "select_fish_episodes", "screen_episodes", "crowd_screen_episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ShoalError(f"{name} must be an integer >= 0, got {value!r}")
        require_non_negative("time_budget_s", self.time_budget_s)
        require_non_negative("select_collision_cm2", self.select_collision_cm2)
        require_positive("wide_offset_cm", self.wide_offset_cm)
        self.task()
        ObservationFilter(self.obs_smoothing)
        self.model()

    @property
    def members(self) -> int:
        """The ensemble's members (1: a single run), `ensemble` or the recipe's when it is None."""
        if self.ensemble is not None:
            return self.ensemble
        recipe = self.algo == "c2vdn" and self.stream_rule == "mean" and self.init_from is None
        return RECIPE_ENSEMBLE if recipe else 1

    @property
    def teach_plan(self) -> tuple[int, ...]:
        """Each member's teach_episodes (a single run: its own): `ensemble_teach_episodes` or the recipe's."""
        if self.ensemble_teach_episodes:
            return self.ensemble_teach_episodes
        if self.ensemble_teach_episodes is None and self.algo == "c2vdn" and self.members > 1:
            return (max(1, round(self.episodes * TEACH_FRACTION)),) * self.members
        return (self.teach_episodes,) * self.members

    @property
    def taught(self) -> bool:
        """Whether the run (or any member of it) has a taught second stage."""
        return any(self.teach_plan)

    @property
    def taught_action_repeat(self) -> int:
        """The taught stage's action_repeat: teach_action_repeat, or the run's own."""
        return self.action_repeat if self.teach_action_repeat is None else int(self.teach_action_repeat)

    @property
    def taught_bunched_start_fraction(self) -> float:
        """The taught stage's bunched_start_fraction: teach_bunched_start_fraction, or the run's own."""
        own = self.teach_bunched_start_fraction
        return self.bunched_start_fraction if own is None else float(own)

    def stage_budgets_s(self) -> tuple[float, float]:
        """The time budget of the first and the taught stage: split in proportion to their decisions (episodes over
        action_repeat; 0: none)."""
        if not self.time_budget_s or not self.teach_episodes:
            return self.time_budget_s, self.time_budget_s
        first, taught = self.episodes / self.action_repeat, self.teach_episodes / self.taught_action_repeat
        share = taught / (first + taught)
        return self.time_budget_s * (1.0 - share), self.time_budget_s * share

    def model(self) -> ModelConfig:
        """The fish model these settings train in."""
        return ModelConfig(dynamics=self.dynamics, motion_noise_direction=self.motion_noise_direction)

    def runtime_meta(self) -> dict:
        """What a policy file records for the policy to run as trained: its on-board filter and neighbour rule."""
        return {"obs_smoothing": self.obs_smoothing, "neighbours": self.neighbours}

    def task(self) -> TaskConfig:
        """The training task these settings describe."""
        import math

        lo, hi = self.pair_arc_deg
        return TaskConfig(
            slot_sampling=self.slot_sampling,
            reward_from=self.reward_from,
            tracking_weight=self.tracking_weight,
            proximity_weight=self.proximity_weight,
            proximity_cm=self.proximity_cm,
            effort_weight=self.effort_weight,
            gap_huber_cm=self.gap_huber_cm,
            gap_dead_band_cm=self.gap_dead_band_cm,
            episode_steps=self.episode_steps,
            min_arc_rad=math.radians(self.min_arc_deg),
            pair_arcs_fraction=self.pair_arcs_fraction,
            pair_arc_range_rad=(math.radians(lo), math.radians(hi)),
            wide_start_fraction=self.wide_start_fraction,
            wide_offset_range_cm=(-self.wide_offset_cm, self.wide_offset_cm),
            bunched_start_fraction=self.bunched_start_fraction,
            unordered_start_fraction=self.unordered_start_fraction,
            neighbours=self.neighbours,
            reward_neighbours=self.reward_neighbours,
        )


@dataclass(frozen=True)
class ReproduceSettings:
    """What `shoal reproduce` runs."""

    seeds: int = 5
    """Training seeds per algorithm (the paper: five trainings)."""
    budget: str = "paper"
    """'paper': 1500 training episodes, as the paper; 'recipe': the recipe's time budget (TrainSettings)."""
    episodes: int | None = None
    """Instead of the budget: this many training episodes and no greedy evaluations (a quick look, the tests)."""
    eval_episodes: int = 10
    """Evaluation episodes per fish count and seed."""
    eval_steps: int = 1500
    """Steps per evaluation episode (60 s)."""
    eval_seed: int = 50_000
    """Seed of the evaluation episodes, the same for every policy: report seeds, never used to choose anything."""
    radius_cm: float = DEFAULT_RADIUS_CM
    """Evaluation radius (the paper: 80 cm)."""
    workers: int = 2
    """Training processes at once."""
    ppo_seeds: int = 0
    """Also train and evaluate the PPO reference (agents.learn.ppo, the sb3 extra) on this many seeds."""
    dynamics: str = "table"
    """Fish model of training and evaluation."""
    motion_noise_direction: str = "uniform"
    """e_M's reading of training and evaluation: 'uniform' or 'along_heading' (docs/model.md)."""

    def __post_init__(self) -> None:
        require_choice("budget", self.budget, BUDGETS)
        if self.episodes is not None and (isinstance(self.episodes, bool) or int(self.episodes) != self.episodes
                                          or self.episodes < 1):  # fmt: skip
            raise ShoalError(f"episodes must be an integer >= 1, got {self.episodes!r}")
        for name in ("seeds", "eval_episodes", "eval_steps", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ShoalError(f"{name} must be an integer >= 1, got {value!r}")
        ModelConfig(dynamics=self.dynamics, motion_noise_direction=self.motion_noise_direction)


BUDGETS = ("paper", "recipe")
