/* Timer1: the 0.5 us time base, extended to 32 bits, and ICP1 capture of camera sync edges. */
#ifndef TIMER_H
#define TIMER_H

void timer_init(void);

#endif
