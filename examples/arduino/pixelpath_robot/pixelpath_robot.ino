// pixelpath_robot.ino: a differential-drive robot driven by pixelpath's serial link.
//
// The line protocol (docs/live.md, "Serial line protocol"): one ASCII line per message, '\n'
// terminated, an optional "*HH" checksum (XOR of every byte before the '*', two hex digits):
//
//   V <seq> <speed_mps> <turn_radps>*HH    velocity (link mode = "velocity")
//   W <seq> <left_radps> <right_radps>*HH  wheel speeds (link mode = "wheels")
//   H <seq>*HH                             heartbeat: keep the current command alive
//
// Every valid line is answered with "A <seq>". Lines starting with '#' are comments both ways.
// Safety: with no valid V/W/H line for TIMEOUT_MS the motors stop by themselves, whatever the
// host does (pixelpath re-sends its command at the link's rate_hz, 20 Hz by default). Malformed
// lines, wrong checksums and non-finite numbers are ignored (and do not refresh the timeout).
//
// Wiring (edit for your motor driver): an H-bridge such as the L298N or TB6612 with one PWM and
// one direction pin per wheel. Set WHEEL_BASE_M, WHEEL_RADIUS_M and MAX_WHEEL_RADPS for your robot;
// pixelpath's link config must use the same wheel_base_m / wheel_radius_m in mode = "wheels".

#include <math.h>
#include <stdlib.h>
#include <string.h>

const unsigned long BAUD = 115200;
const unsigned long TIMEOUT_MS = 500;   // the robot-side timeout
const float WHEEL_BASE_M = 0.16;        // distance between the wheels' contact points
const float WHEEL_RADIUS_M = 0.033;
const float MAX_WHEEL_RADPS = 20.0;     // wheel speed at full PWM

const int LEFT_PWM = 5, LEFT_DIR = 4, RIGHT_PWM = 6, RIGHT_DIR = 7;

const int MAX_LINE = 80;
char line[MAX_LINE + 1];
int lineLength = 0;
bool lineOverflow = false;

bool moving = false;                    // a command is being applied
unsigned long lastHeardMs = 0;

void setWheel(int pwmPin, int dirPin, float radps) {
  float duty = fabs(radps) / MAX_WHEEL_RADPS * 255.0;
  if (duty > 255.0) duty = 255.0;
  digitalWrite(dirPin, radps >= 0 ? HIGH : LOW);
  analogWrite(pwmPin, (int)duty);
}

void stopMotors() {
  setWheel(LEFT_PWM, LEFT_DIR, 0.0);
  setWheel(RIGHT_PWM, RIGHT_DIR, 0.0);
  moving = false;
}

int hexDigit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

// Checks and strips the "*HH" checksum; true when it is absent or right.
bool checksumOk(char *s) {
  char *star = strchr(s, '*');
  if (star == NULL) return true;
  unsigned char x = 0;
  for (char *p = s; p < star; ++p) x ^= (unsigned char)*p;
  int hi = hexDigit(star[1]), lo = star[1] ? hexDigit(star[2]) : -1;
  if (hi < 0 || lo < 0 || star[3] != '\0') return false;
  *star = '\0';
  return x == (unsigned char)(hi * 16 + lo);
}

bool parseNumber(const char *text, float *out) {
  if (text == NULL) return false;
  char *end;
  double value = strtod(text, &end);
  if (end == text || *end != '\0' || isnan(value) || isinf(value)) return false;
  *out = (float)value;
  return true;
}

void handleLine(char *s) {
  if (s[0] == '\0' || s[0] == '#') return;
  if (!checksumOk(s)) return;
  char *kind = strtok(s, " ");
  char *seqText = strtok(NULL, " ");
  if (kind == NULL || seqText == NULL || kind[1] != '\0') return;
  char *end;
  unsigned long seq = strtoul(seqText, &end, 10);
  if (*end != '\0') return;
  if (kind[0] == 'H') {
    if (strtok(NULL, " ") != NULL) return;
    lastHeardMs = millis();
  } else if (kind[0] == 'V' || kind[0] == 'W') {
    float a, b;
    if (!parseNumber(strtok(NULL, " "), &a) || !parseNumber(strtok(NULL, " "), &b)) return;
    if (strtok(NULL, " ") != NULL) return;
    float left = a, right = b;
    if (kind[0] == 'V') {  // a = speed [m/s], b = turn rate [rad/s]
      float half = 0.5 * b * WHEEL_BASE_M;
      left = (a - half) / WHEEL_RADIUS_M;
      right = (a + half) / WHEEL_RADIUS_M;
    }
    setWheel(LEFT_PWM, LEFT_DIR, left);
    setWheel(RIGHT_PWM, RIGHT_DIR, right);
    moving = (left != 0.0 || right != 0.0);
    lastHeardMs = millis();
  } else {
    return;
  }
  Serial.print("A ");
  Serial.println(seq);
}

void setup() {
  pinMode(LEFT_PWM, OUTPUT);
  pinMode(LEFT_DIR, OUTPUT);
  pinMode(RIGHT_PWM, OUTPUT);
  pinMode(RIGHT_DIR, OUTPUT);
  stopMotors();
  Serial.begin(BAUD);
  Serial.println("# pixelpath_robot ready");
}

void loop() {
  while (Serial.available() > 0) {
    int c = Serial.read();
    if (c == '\n') {
      line[lineLength] = '\0';
      if (!lineOverflow) handleLine(line);
      lineLength = 0;
      lineOverflow = false;
    } else if (c != '\r') {
      if (lineLength < MAX_LINE) {
        line[lineLength++] = (char)c;
      } else {
        lineOverflow = true;  // dropped whole at its newline
      }
    }
  }
  if (moving && millis() - lastHeardMs > TIMEOUT_MS) {
    stopMotors();
    Serial.println("# timeout: stopped");
  }
}
