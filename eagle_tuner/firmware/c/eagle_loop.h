/* The main loop over the board interface: a sample when the board has one (step, motors, state
 * frame), and the serial line in between. C99. */
#ifndef EAGLE_LOOP_H
#define EAGLE_LOOP_H

#include "eagle_fc.h"
#include "eagle_link.h"

/* Run until *stop becomes nonzero or the board stops (its negative code is returned; 0 on stop). */
int eagle_run(eagle_fc_t *fc, eagle_link_t *link, volatile int *stop);

/* One pass of the loop (what eagle_run repeats): returns 1 if a sample was stepped, 0 if not,
 * < 0 if the board stopped. */
int eagle_run_once(eagle_fc_t *fc, eagle_link_t *link, uint32_t wait_us);

#endif
