# semantic_mapping — set-up, build, tests and demo on Debian 12 (ROS 1 from Debian's packages).
#   make demo    the main job on the built-in default data
#   make test    unit tests, launch-level tests (real master), Python 3.8 compatibility check
SHELL := /bin/bash
.DEFAULT_GOAL := help

ROOT    := $(abspath .)
VENV    := $(ROOT)/.venv
PY      := $(VENV)/bin/python
WS      := $(ROOT)/.ws
STAMPS  := $(ROOT)/.stamps
RUN     := $(ROOT)/scripts/rosenv.sh
SHARED  ?= $(abspath $(ROOT)/../shared)
export SEMANTIC_MAPPING_SHARED ?= $(SHARED)

APT_PKGS := ros-core rosbash rosout catkin ros-message-generation ros-message-runtime \
	python3-rospy python3-roslaunch python3-rostest python3-rosbag python3-rosunit \
	librostest-dev python3-rosnode python3-rosservice python3-rostopic python3-rosmsg python3-rosgraph \
	python3-message-filters python3-tf2-ros python3-tf2-msgs tf2-tools \
	ros-std-msgs ros-std-srvs ros-sensor-msgs ros-geometry-msgs ros-visualization-msgs \
	ros-diagnostic-msgs \
	python3-std-msgs python3-std-srvs python3-sensor-msgs python3-geometry-msgs \
	python3-visualization-msgs python3-diagnostic-msgs \
	libstd-msgs-dev libstd-srvs-dev libsensor-msgs-dev libgeometry-msgs-dev \
	libvisualization-msgs-dev \
	python3-venv python3-dev python3-yaml build-essential cmake

# RViz under a virtual X server: make screenshot and the rviz rostest of make test (not make setup)
VIEW_APT_PKGS := rviz python3-rviz xvfb

PKG_SOURCES := package.xml CMakeLists.txt setup.py $(wildcard msg/*.msg srv/*.srv)

.PHONY: help setup apt apt-view venv links build model test py38 demo eval-real eval-revisit screenshot \
	pictures bench stress clean

help:
	@echo "make demo   - run the pipeline on the built-in data (does set-up first)"
	@echo "make test   - unit tests, rostests and the Python 3.8 check (does set-up first)"
	@echo "make setup  - apt packages, .venv, catkin workspace in .ws, the default model (idempotent)"
	@echo "make eval-real - map the shared real clip (ONNX detector) and score it against its annotation"
	@echo "make screenshot - the shipped RViz config in real RViz (Xvfb) during the demo bag, checked"
	@echo "make eval-revisit - change detection: two visits of the lab, checked (UPDATE=1: README)"
	@echo "make pictures - the README's RViz screenshot and detector view (docs/)"
	@echo "make bench  - benchmarks (results in bench/)"
	@echo "make stress - long fault, load and replay runs (minutes; results in stress/out/)"

setup: apt venv build model

# apt-get install the Debian packages $(1); skipped when every one is installed already.
define apt_install
@missing=$$(dpkg-query -W -f='$${Package} $${Status}\n' $(1) 2>/dev/null \
    | awk '$$4 == "installed" {print $$1}' | sort | comm -13 - <(tr ' ' '\n' <<< "$(1)" | sed '/^$$/d' | sort)); \
if [ -n "$$missing" ]; then \
  echo "installing Debian packages: $$missing"; \
  SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo); \
  $$SUDO apt-get update -q && \
  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $(1); \
fi
endef

# Debian's ROS 1 packages.
apt:
	$(call apt_install,$(APT_PKGS))

# RViz, its Python bindings and Xvfb (make screenshot, make test's rviz rostest).
apt-view:
	$(call apt_install,$(VIEW_APT_PKGS))

venv: $(STAMPS)/venv

$(STAMPS)/venv: requirements.txt requirements-test.txt
	@mkdir -p $(STAMPS)
	@[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt -r requirements-test.txt
	@touch $@

build: links $(STAMPS)/build

# The workspace's package directory links each top-level entry of the repository (not the
# repository itself, which holds .ws and .venv: rosrun/roslaunch would crawl into them).
WS_PKG    := $(WS)/src/semantic_mapping
WS_LINKED := $(filter-out out demo_output,$(notdir $(wildcard $(ROOT)/*)))

links:
	@mkdir -p $(WS)/src
	@if [ -L $(WS_PKG) ]; then rm $(WS_PKG); fi
	@mkdir -p $(WS_PKG)
	@for l in $(WS_PKG)/*; do [ -L "$$l" ] || continue; case " $(WS_LINKED) " in *" $$(basename $$l) "*) ;; *) rm "$$l";; esac; done
	@for e in $(WS_LINKED); do ln -sfn $(ROOT)/$$e $(WS_PKG)/$$e; done

$(STAMPS)/build: $(STAMPS)/venv $(PKG_SOURCES) | links
	@mkdir -p $(STAMPS)
	cd $(WS) && unset PYTHONPATH CMAKE_PREFIX_PATH && catkin_make -DPYTHON_EXECUTABLE=$(PY) \
	    -DCATKIN_ENABLE_TESTING=ON -DCMAKE_BUILD_TYPE=Release > $(WS)/build.log 2>&1 \
	    || { tail -40 $(WS)/build.log; exit 1; }
	@touch $@

# The default model: the float32 export of the shared int8 model, made once into the model cache
# ($XDG_CACHE_HOME/semantic_mapping/models, outside the repository) and checked by sha256 on
# every run (a stale or corrupt export is remade; see tools/model_cache).
model: build
	$(RUN) $(PY) $(ROOT)/tools/model_cache --setup

test: setup apt-view
	$(RUN) $(PY) -m pytest -q test/unit
	$(RUN) $(ROOT)/scripts/run_rostests.sh
	$(MAKE) --no-print-directory py38

# Python 3.8 compatibility (Noetic on Ubuntu 20.04) of everything the package ships.
py38: venv
	$(VENV)/bin/vermin --no-tips --violations --eval-annotations -t=3.8- \
	    src nodes $(wildcard tools) test bench scripts setup.py
	@echo "python 3.8 compatibility: OK"

# make demo                       simulator lab scene, ground-truth detector, evaluation
# make demo MODEL=m.onnx FRAMES=dir  the ONNX detector on a real RGB-D folder (7-Scenes / TUM)
demo: setup
	$(RUN) $(PY) $(ROOT)/scripts/demo.py $(if $(MODEL),--model $(MODEL)) $(if $(FRAMES),--frames $(FRAMES))

# The shared real clip (7-Scenes redkitchen 0-299): map it with the real detector and score it
# against data/redkitchen/annotations.json (make eval-real UPDATE=1 also rewrites the README's table).
eval-real: setup
	$(RUN) $(PY) $(ROOT)/scripts/eval_real.py $(if $(UPDATE),--update-readme)

# Change detection on two visits of the simulator's lab (the demo bag, then a second visit with
# objects removed, moved and hidden): maps, checks, before/after picture (UPDATE=1: the README's).
eval-revisit: setup
	$(RUN) $(PY) $(ROOT)/scripts/eval_revisit.py $(if $(UPDATE),--update-readme)

# The shipped RViz config in RViz under Xvfb while the pipeline maps the demo bag (recorded
# once, as make demo does): screenshot and checks in demo_output/rviz/, the README's docs/rviz.png.
screenshot: setup apt-view
	$(RUN) $(PY) $(ROOT)/scripts/screenshot.py --docs

# The README's live pictures: the RViz screenshot and one real frame through the detector.
# (The 3D pictures of the maps come with their figures: make demo / eval-real with UPDATE=1.)
pictures: screenshot
	$(RUN) $(PY) $(ROOT)/scripts/detector_view.py --docs

bench: setup
	$(RUN) $(PY) -m bench

# Long reliability runs (load, long replay, fuzzing with more examples); not part of make test.
stress: setup
	$(RUN) $(PY) $(ROOT)/scripts/stress.py

clean:
	rm -rf $(WS) $(STAMPS) $(VENV)
