# Convenience aliases; dev.sh is the one source of truth (it needs no make).
.PHONY: demo test bench
demo:
	bash dev.sh demo
test:
	bash dev.sh test
bench:
	bash dev.sh bench
