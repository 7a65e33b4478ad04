# contin: all set-up happens here.  `make test` and `make figures` work on a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed

.PHONY: all test figures bench venv clean fig2 fig3 fig4 fig5 fig6 fig7 fig8 fig9 fig10 fig11 smooth basins report

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,dask]'
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	CONTIN_COMPILE=$${CONTIN_COMPILE:-off} $(PY) -m pytest -q -p no:cacheprovider tests

figures: $(STAMP)
	$(PY) -m figures all

fig2 fig3 fig4 fig5 fig6 fig7 fig8 fig9 fig10 fig11 smooth basins report: $(STAMP)
	$(PY) -m figures $@

bench: $(STAMP)
	$(PY) -m bench
	$(PY) -m bench.sweep

clean:
	rm -rf $(VENV) build *.egg-info
