# Host test of the actuator sketch: g++ against the Arduino/Wire mocks in this folder.
CXXFLAGS ?= -std=gnu++11 -O1 -g -Wall -Wextra -Werror -Wconversion -fsanitize=address,undefined

test_sketch: test_sketch.cpp Arduino.h Wire.h ../phelp_actuators/phelp_actuators.ino
	$(CXX) $(CXXFLAGS) -I. -x c++ test_sketch.cpp -o $@

run: test_sketch
	./test_sketch

.PHONY: run
.DEFAULT_GOAL := run
