# dieselgov: the user's verbs. Every target installs what it needs into a project-local .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo identify generate build a2l check report sil faults soak budget fuzz test bench tune tune-pid tune-predictive typetest claim claim-campaign fronts xcp campaign campaign-scaling campaign-breakdown ablation clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# the CLI of this tree (python -m: also right where the venv is shared with another checkout)
DG     := $(PY) -m hil.cli

# ---------------------------------------------------------------------------- file rules --
# Each artifact has one writer and is remade only when what it is made from changed:
#   identify -> build/design/design.json  (engine and design parameters, the plant/ and controllers/ Python)
#   generate -> build/generated/*          (the design, codegen/, the DBC, the engine file); .stamp marks the
#                                           last generation (generate rewrites only the files that change)
#   build    -> build/ecu/release/         (the cffi host module, from the generated folder + firmware/)
#   budget   -> build/ppc/dg_ecu.elf       (the PowerPC ELF, from the generated folder + firmware/)
# The Python stages never regenerate another stage's artifact: a build given a missing or stale
# generated folder stops and names `make generate`. The venv is an order-only prerequisite: a
# reinstall does not remake the design.
DESIGN    := build/design/design.json
# issue 24's other designs (their rules below, with make claim)
PAPER_DESIGN := build/design/paper.json
PREDICTIVE_DESIGN := build/design/predictive.json
PID150_DESIGN := build/design/pid-w-150.json
PRED_GENERATED := build/generated-predictive
GENERATED := build/generated
GEN_STAMP := $(GENERATED)/.stamp
HOST      := build/ecu/release/stamp
ELF       := build/ppc/dg_ecu.elf
DESIGN_INPUTS := plant/engine.toml controllers/design.toml controllers/pid_gains.toml $(wildcard plant/*.py controllers/*.py)
# codegen/can_c.py renders dg_can.[ch] from the DBC with cantools and dg_can_map.h (the C's scales and the
# Governor choice -> law table); `python -m candb --write` first writes the DBC's Governor choices from
# controllers/registry.py (the shipped DBC names the ECU's laws for any outside tool)
CODEGEN_INPUTS := $(wildcard codegen/*.py codegen/templates/*.j2) $(wildcard candb/*.py) candb/engine.dbc controllers/registry.py plant/engine.toml
FIRMWARE_INPUTS := $(wildcard firmware/src/*.c firmware/src/*.h firmware/include/*.h)
# the XCP device secret (a build input: DIESELGOV_XCP_SECRET names its file, else a random development
# default drawn once into build/xcp/): its header is rewritten only when the secret changes, so that a
# new secret rebuilds the firmware and the seed&key library (hil/host/secret.py)
XCP_SECRET := build/xcp/dg_xcp_secret.h

$(DESIGN): $(DESIGN_INPUTS) | $(STAMP)
	$(DG) identify --out $@

$(GEN_STAMP): $(DESIGN) $(CODEGEN_INPUTS) | $(STAMP)
	$(PY) -m candb --write
	$(DG) generate --design $(DESIGN) --out $(GENERATED)
	touch $@

$(XCP_SECRET): FORCE | $(STAMP)
	@$(PY) -m hil.host.secret >/dev/null

.PHONY: FORCE
FORCE:

$(HOST): $(GEN_STAMP) $(FIRMWARE_INPUTS) $(XCP_SECRET) hil/host/build.py | $(STAMP)
	$(PY) -m hil.host.build --generated $(GENERATED)
	touch $@

$(ELF): $(GEN_STAMP) $(FIRMWARE_INPUTS) $(XCP_SECRET) $(wildcard firmware/port/*) hil/budget/elf.py | $(STAMP)
	@command -v powerpc-linux-gnu-gcc >/dev/null || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc-powerpc-linux-gnu; }
	$(PY) -c "from hil.budget import build_elf; print(build_elf())"
	touch $@

# ----------------------------------------------------------------------------- the verbs --
## demo: the main job: engine-model figures, the software study (build/report/), the ECU C
## (build/generated/) and its A2L (build/a2l/), and the SIL runs over CAN (build/sil/; the predictive governor
## DOLMMPC-P's firmware against the best tuned PID, build/sil-predictive/)
demo: $(DESIGN) $(HOST) build/a2l/dg_ecu_host.a2l $(PRED_GENERATED)/.stamp
	$(DG) demo --out build/report
	$(DG) report --design $(DESIGN) --out build/report
	$(DG) sil --out build/sil
	$(SIL_PREDICTIVE)

## identify: the control models and the design file
identify: $(DESIGN)

## generate: fixed-point C tables, calibration and the CAN code from the design, into build/generated/
generate: $(GEN_STAMP)

## build: the firmware for the host (strict flags) wrapped by cffi, into build/ecu/
build: $(HOST)

## a2l: the ECU's A2L (ASAM MCD-2 MC 1.7, XCP on CAN: calibration, measurements, DAQ at the control step)
## for the host module and for the PowerPC ELF, from the generated calibration and each build's symbols;
## each is re-imported with pya2ldb and read back, and the target fails on any warning or error
A2L_INPUTS := codegen/a2l.py codegen/a2l_xcp.py codegen/elf.py codegen/templates/dg_ecu.a2l.j2 codegen/templates/dg_xcp.aml candb/engine.dbc \
              firmware/include/dg_gov.h firmware/include/dg_status.h hil/cli/calibration.py
build/a2l/dg_ecu_host.a2l: $(HOST) $(A2L_INPUTS) | $(STAMP)
	$(DG) a2l --elf host --out $@
build/a2l/dg_ecu_ppc.a2l: $(ELF) $(A2L_INPUTS) | $(STAMP)
	$(DG) a2l --elf ppc --out $@
a2l: build/a2l/dg_ecu_host.a2l build/a2l/dg_ecu_ppc.a2l

## check: static analysis of the firmware and generated C (cppcheck must be clean). MISRA C:2012
## addon findings are counted by category (Mandatory / Required / Advisory) for the hand-written
## firmware and the generated code apart (hil/host/misra.py; the report in build/misra.txt); with
## MISRA_STRICT=1 (the default) a Mandatory or Required finding in the hand-written firmware fails
## the check (the kept Advisory deviations are listed in firmware/README.md).
## dg_comm.c includes the cantools-generated dg_can.h and dg_can_map.h, which generate writes.
MISRA_STRICT ?= 1
CPPCHECK_ARGS := --std=c99 --quiet -I firmware/include -I firmware/src -I build/generated -I build/xcp firmware/src \
                 build/generated/dg_tables.c build/generated/dg_laws.c
check: $(GEN_STAMP) $(XCP_SECRET)
	@command -v cppcheck >/dev/null || { echo "cppcheck not found: apt-get install cppcheck"; exit 1; }
	cppcheck --enable=warning,style,performance,portability --error-exitcode=1 --inline-suppr $(CPPCHECK_ARGS)
	@cppcheck --addon=misra $(CPPCHECK_ARGS) 2> build/misra.txt || true
	$(PY) -m hil.host.misra build/misra.txt --strict $(MISRA_STRICT)

## sil: the firmware (every law the ECU runs: DOLMMPC, PID, PID-GS, PID-W) governs the engine model over a python-can
## bus (the in-process lockstep bus); DOLMMPC against the best tuned PID, the SIMC PID labelled the textbook reference;
## then the firmware generated from build/design/predictive.json, whose DOLMMPC is the predictive governor DOLMMPC-P
## (the wave oscillator and the scheduled weights), against the tuned PIDs, into build/sil-predictive/
sil: $(HOST) $(PRED_GENERATED)/.stamp
	$(DG) sil --out build/sil
	$(SIL_PREDICTIVE)

# DOLMMPC-P's firmware: its generated C (build/generated-predictive/, its host build beside it)
$(PRED_GENERATED)/.stamp: $(PREDICTIVE_DESIGN) $(GEN_STAMP)
	$(DG) generate --design $(PREDICTIVE_DESIGN) --out $(PRED_GENERATED)
	touch $@
SIL_PREDICTIVE = $(DG) sil --design $(PREDICTIVE_DESIGN) --generated $(PRED_GENERATED) --controllers DOLMMPC,PID-GS,PID-W \
	  --out build/sil-predictive

## faults: the fault matrix: every fault (frame loss, jitter, missing and extra teeth, cam, bus silence,
## corruption, lost reference, command delay) on every scenario with the DOLMMPC and PID firmware over the
## SIL bus, each run checked (verdict, overspeed, status bits), into build/faults/ (about 2 min on 2 cores);
## PAIRS=1: every two faults of different kinds at once (build/faults/pairs.md, about 25 min on 2 cores),
## PAIRS=ci: one fault per kind, in pairs, on start, load_step and steady (the form make test runs)
PAIRS ?=
faults: $(HOST)
	$(DG) faults $(if $(filter 1 all,$(PAIRS)),--pairs all)$(if $(filter ci,$(PAIRS)),--pairs ci) --out build/faults

## soak: one long SIL run on the lockstep bus (3 600 s simulated), peak memory against 300 MB
soak: $(HOST)
	$(PY) -m hil.study.bench soak

## xcp: pyxcp as the XCP master of the firmware during a SIL run (load_step, PID): reads Kp, halves it live,
## reads it back, records DAQ of speed, fuel and disturbance at every control step (build/xcp/: MDF4 and CSV).
## XCP_ARGS replaces the example (`.venv/bin/python -m hil.cli xcp --help`; --list names every value)
XCP_ARGS ?= --governor PID --get cal.pid_kp@0.5 --set cal.pid_kp=0.64@1.0 --get cal.pid_kp@1.1 --daq meas.x,meas.u,meas.z2
xcp: $(HOST)
	$(DG) xcp $(XCP_ARGS) --out build/xcp

## budget: cycles per 120 deg window of all CPU work (interrupts through the port layer, the memory system),
## the firmware cross-compiled for PowerPC and emulated, over the scenarios and fault runs (installs Debian's
## gcc-powerpc-linux-gnu when missing); SCENARIOS=steady for one scenario, FAULTS="case,.." or none,
## fails on the 2000-cycle goal as well as on the share; ENFORCE=0 reports the goal without failing on it.
## First the static bound of each interrupt handler beside a 2 s steady replay's measured worst (dieselgov wcet,
## build/budget/wcet.md): fails when a measure exceeds its bound, i.e. the analysis is wrong
ENFORCE ?= 1
SCENARIOS ?= start,first_loading,accel_decel,load_step,periodic_load,steady
FAULTS ?=
budget: $(ELF) $(HOST) $(DESIGN)
	$(DG) wcet --out build/budget
	$(DG) budget --scenarios $(SCENARIOS) $(if $(FAULTS),--faults "$(FAULTS)") $(if $(filter 0,$(ENFORCE)),--no-enforce) --out build/budget

## fuzz: libFuzzer over the CAN frame handlers, the crank/cam decoder and the XCP slave (XcpCmd frames
## mixed with the engine's traffic through dg_comm_rx, and a second slave over guarded memory;
## firmware/fuzz/), for FUZZ_SECONDS, then the line coverage of each firmware file from a replay of the
## corpus; fails on a finding (in build/fuzz/). FUZZ_RECOVERY=0 drops the assertion that governing
## resumes after the fuzzed input. Installs Debian's clang, llvm and libclang-rt-dev when missing.
FUZZ_SECONDS ?= 600
FUZZ_RECOVERY ?= 1
fuzz: $(GEN_STAMP) $(XCP_SECRET)
	@{ command -v clang && command -v llvm-profdata && command -v llvm-cov && \
	   test -e "$$(clang -print-resource-dir)/lib/linux/libclang_rt.fuzzer-$$(uname -m).a"; } >/dev/null 2>&1 || \
	   { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq clang llvm libclang-rt-dev; }
	$(PY) firmware/fuzz/run.py --seconds $(FUZZ_SECONDS) --recovery $(FUZZ_RECOVERY)

## report: the software study (every controller over every scenario): metrics and Figs. 7-11
report: $(DESIGN)
	$(DG) report --design $(DESIGN) --out build/report

## ablation: DOLMMPC's predictive options ([mpc_options]) one at a time, all on and the chosen set, beside
## PID-GS: IAE and fuel activity per scenario, seeds 1-3, into build/ablation/ablation.md (and .json)
ablation: $(DESIGN) $(PREDICTIVE_DESIGN) | $(STAMP)
	$(PY) -m hil.study.ablation --design $(DESIGN) --predictive $(PREDICTIVE_DESIGN) --out build/ablation

## tune: the PID tuner (PID-T, and PID-GS per reference speed), then the MPC tuner (gamma_u, the observer's
## k_h and c, the horizon) on the same objective over closed loops of the tuning set, into a new design file
## build/design/tuned.json beside the identified one, and the Pareto plot into build/tune/ (about 5 min)
TUNED := build/design/tuned.json
tune: $(TUNED)
$(TUNED): $(DESIGN) hil/tuning/tune.py hil/tuning/tune_mpc.py controllers/pid.py | $(STAMP)
	$(DG) tune --design $(DESIGN) --out $(TUNED)
	$(DG) tune --mpc --horizons 10,15,20 --design $(DESIGN) --out $(TUNED) --plots build/tune

## tune-pid: the global tuner of a PID family (FAMILY=PID-GS or PID-W): CMA-ES with restarts over the whole
## schedule, then Powell, on the tuning set; every restart also on the evaluation set (hil/tuning/sets.py). The
## convergence table into build/tune/, the tuned design build/design/tuned-$(FAMILY).json, and its gains file
## build/tune/gains-$(FAMILY).toml only where they beat today's on the evaluation set (copy it over
## controllers/pid_gains.toml to ship them). About 10-20 min on 2 shared cores (TUNE_ARGS=, e.g. --budget 30)
FAMILY ?= PID-GS
TUNE_ARGS ?=
tune-pid: $(DESIGN) | $(STAMP)
	$(DG) tune --family $(FAMILY) --design $(DESIGN) --out build/design/tuned-$(FAMILY).json --plots build/tune \
	  --gains-out build/tune/gains-$(FAMILY).toml $(TUNE_ARGS)

## claim: issue 24's claim measured on the evaluation set (hil/tuning/claim.py): the tuned PIDs, DOLMMPC (tuned and
## the paper's weights) and DOLMMPC-P (design-predictive.toml: the wave oscillator and the scheduled weights) per
## scenario and on the aged engine, each against the best tuned PID, start against the
## limiter's bound; into build/claim/claim.md
$(PAPER_DESIGN): controllers/design-paper.toml controllers/pid_gains.toml | $(STAMP)
	$(DG) identify --design-params controllers/design-paper.toml --out $@
$(PREDICTIVE_DESIGN): controllers/design-predictive.toml controllers/pid_gains.toml | $(STAMP)
	$(DG) identify --design-params controllers/design-predictive.toml --out $@
# the PID-W of the 150-evaluation tune (hil/tuning/pid_gains_150.toml): lower IAE, more fuel activity than the
# packaged one; the claim's best PID is the lowest IAE among all its PIDs, this one too
$(PID150_DESIGN): hil/tuning/pid_gains_150.toml $(DESIGN_INPUTS) | $(STAMP)
	$(DG) identify --gains hil/tuning/pid_gains_150.toml --out $@
claim: $(DESIGN) $(PAPER_DESIGN) $(PREDICTIVE_DESIGN) $(PID150_DESIGN)
	$(PY) -m hil.tuning.claim PID-GS=PID-GS:$(DESIGN) PID-W=PID-W:$(DESIGN) PID-W-150=PID-W:$(PID150_DESIGN) \
	  DOLMMPC=DOLMMPC:$(DESIGN) DOLMMPC-paper=DOLMMPC:$(PAPER_DESIGN) DOLMMPC-P=DOLMMPC:$(PREDICTIVE_DESIGN) \
	  --out build/claim/claim.md

## tune-predictive: the same global tuner for the predictive governor DOLMMPC-P (its weights, blend, wave estimator
## and observer k_h; hil/tuning/families.py) from build/design/predictive.json, on the same tuning set and objective as
## the PIDs; the convergence table into build/tune/, the tuned design build/design/tuned-DOLMMPC-P.json (copy the
## printed values into controllers/design-predictive.toml to ship them). About 20-30 min on 2 cores
tune-predictive: $(PREDICTIVE_DESIGN) | $(STAMP)
	$(DG) tune --family DOLMMPC-P --design $(PREDICTIVE_DESIGN) --out build/design/tuned-DOLMMPC-P.json --plots build/tune \
	  $(TUNE_ARGS)

## fronts: each family's front of IAE against fuel activity per class on the evaluation set (hil/tuning/fronts.py:
## the PIDs by their tuner at fuel weights 5 and 80 beside the packaged 20, DOLMMPC paper over gamma_u, DOLMMPC-P over
## its steady gamma_u), the packaged designs marked; into build/fronts/ (about 10 min on 2 cores)
fronts: $(DESIGN) $(PAPER_DESIGN) $(PREDICTIVE_DESIGN)
	$(PY) -m hil.tuning.fronts --design $(DESIGN) --paper $(PAPER_DESIGN) --predictive $(PREDICTIVE_DESIGN) --out build/fronts

## claim-campaign: campaigns/claim_sea.toml, DOLMMPC-P against PID-W over 1 000 sea and engine variants (float)
claim-campaign: $(PREDICTIVE_DESIGN)
	$(DG) campaign campaigns/claim_sea.toml --out build/campaign/claim_sea $(if $(RESUME),--resume)

## typetest: ISO 8528-5 (G1-G3) and IACS UR M3 load acceptance and rejection of the DOLMMPC firmware over the
## SIL bus on the generator set, into build/typetest/ (GOVERNOR=, TRANSPORT=float|direct|sil, CLASS=G2)
GOVERNOR ?= DOLMMPC
TRANSPORT ?= sil
CLASS ?= G2
typetest: $(HOST)
	$(DG) typetest --governor $(GOVERNOR) --transport $(TRANSPORT) --class $(CLASS) --design $(DESIGN) --out build/typetest

## test: the test suite (its session runs the same pipeline: tests/conftest.py) in random order (pytest-randomly:
## the seed is printed; SEED=N repeats that order). It first installs what the budget, fuzz and PowerPC tests
## need when missing, where it can (as root or with passwordless sudo: tests/support/tools.py), and ends with
## one line naming the groups that skipped and the command that installs what they need (or "skipped: nothing")
SEED ?=
test: $(HOST)
	@$(PY) -m tests.support.tools install
	@seed=$(or $(SEED),$$(od -An -N4 -tu4 /dev/urandom | tr -d ' ')); \
	  echo "make test: random order, seed $$seed (make test SEED=$$seed repeats it)"; \
	  $(PY) -m pytest -q -p randomly --randomly-seed=$$seed

## campaign: a robustness campaign on dask.distributed into build/campaign/<name>/ (results as Parquet, report.md):
## SPEC= the campaign file (default campaigns/sea_and_engine.toml: DOLMMPC against PID-GS, the firmware called
## directly, 10 000 runs of 20 s over engine and sea spreads; not run by make test); RUNS=N variants in place of
## the file's; WORKERS= local worker processes (default one per core); SCHEDULER=tcp://HOST:8786 an existing
## scheduler (or DIESELGOV_SCHEDULER); RESUME=1 continues an interrupted one; OUT= another folder
SPEC ?= campaigns/sea_and_engine.toml
campaign: $(HOST)
	$(DG) campaign $(SPEC) $(if $(RUNS),--runs $(RUNS)) $(if $(WORKERS),--workers $(WORKERS)) \
	  $(if $(SCHEDULER),--scheduler $(SCHEDULER)) $(if $(OUT),--out $(OUT)) $(if $(filter 1,$(RESUME)),--resume)

## campaign-scaling: the first RUNS variants of SPEC (default 100: 200 runs) on 1 and on all cores: wall time,
## runs per hour, efficiency, the whole campaign's wall time projected
campaign-scaling: $(HOST)
	$(PY) -m hil.campaign.bench $(SPEC) --runs $(or $(RUNS),100)

## campaign-breakdown: where a run of SPEC spends its time (RUNS variants, default 20, in one process), by part
campaign-breakdown: $(HOST)
	$(PY) -m hil.campaign.bench $(SPEC) --runs $(or $(RUNS),20) --breakdown

## bench: speed of the engine model and per-step time of the float controllers
bench: $(DESIGN) $(HOST)
	$(DG) bench --design $(DESIGN)

clean:
	rm -rf build
