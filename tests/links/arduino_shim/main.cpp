// Runs the sketch: setup(), then loop() every millisecond until stdin closes.
#include "Arduino.h"

int main() {
  setup();
  while (!Serial.eof) {
    loop();
    usleep(1000);
  }
  return 0;
}
