// A tiny host stand-in for the Arduino API, enough to run examples/arduino's sketch on stdin/stdout
// in a test: Serial is the process's stdin/stdout (a pty in the test), millis() the monotonic
// clock, and every PWM or direction write is a line on stderr ("PWM <pin> <value>", "DIR ...").
#pragma once
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fcntl.h>
#include <unistd.h>

#define HIGH 1
#define LOW 0
#define OUTPUT 1
using std::isinf;
using std::isnan;

inline unsigned long millis() {
  using namespace std::chrono;
  static const auto start = steady_clock::now();
  return (unsigned long)duration_cast<milliseconds>(steady_clock::now() - start).count();
}
inline void pinMode(int, int) {}
inline void digitalWrite(int pin, int value) { std::fprintf(stderr, "DIR %d %d\n", pin, value); }
inline void analogWrite(int pin, int value) { std::fprintf(stderr, "PWM %d %d\n", pin, value); }

struct SerialShim {
  int pending = -1;
  bool eof = false;
  void begin(unsigned long) { fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK); }
  int available() {
    if (pending >= 0) return 1;
    unsigned char c;
    ssize_t n = ::read(0, &c, 1);
    if (n == 1) { pending = c; return 1; }
    if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK)) eof = true;
    return 0;
  }
  int read() { int c = pending; pending = -1; return c; }
  void print(const char *s) { std::fputs(s, stdout); std::fflush(stdout); }
  void println(const char *s) { std::printf("%s\n", s); std::fflush(stdout); }
  void println(unsigned long v) { std::printf("%lu\n", v); std::fflush(stdout); }
};
inline SerialShim Serial;

void setup();
void loop();
