/* mps2-an386 has 32 external interrupt lines (CMSDK UARTs, timers, ...).
   cortex-m-rt's `device` feature (switched on for the whole boards
   workspace by the STM32 PAC) expects this file; every line goes to
   DefaultHandler through `__INTERRUPTS` in src/main.rs, so nothing needs
   PROVIDE here. */
