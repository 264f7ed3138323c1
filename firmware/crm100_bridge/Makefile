# CRM100 bridge firmware: host tests and the cross build (README.md in this folder).
#   make host-test   gcc: unit tests of the core against the simulated CRM100, frames to $(BUILD)/host
#   make cross       arm-none-eabi-gcc: the NUCLEO-F446RE image, its flash and RAM size and CPU estimate
BUILD ?= build
HOST_CC ?= gcc
CROSS ?= arm-none-eabi-
RATE_HZ ?= 1000
WARN = -std=c99 -Wall -Wextra -Werror -pedantic
HOST_CFLAGS = $(WARN) -O2 -Icore
ARM_CFLAGS = $(WARN) -O2 -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -ffunction-sections -fdata-sections \
             -Icore -DBRIDGE_RATE_HZ=$(RATE_HZ)u
ARM_LDFLAGS = -T board/nucleo_f446re/stm32f446re.ld -nostartfiles --specs=nano.specs --specs=nosys.specs \
              -Wl,--gc-sections -Wl,-Map=$(BUILD)/arm/crm100_bridge.map
CORE = core/bridge.c
CORE_H = core/bridge.h core/bridge_port.h core/crm100_protocol.h
SIM = host/sim_crm100.c host/port_host.c
SIM_H = host/sim_crm100.h host/port_host.h
BOARD = board/nucleo_f446re/main.c board/nucleo_f446re/startup.c

.PHONY: all host-test host cross clean
all: host-test cross

host: $(BUILD)/host/test_bridge $(BUILD)/host/bridge_stream $(BUILD)/host/libcrm100_sim.so

host-test: host
	$(BUILD)/host/test_bridge $(BUILD)/host

$(BUILD)/host/test_bridge: $(CORE) $(SIM) host/test_bridge.c $(CORE_H) $(SIM_H)
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) $(CORE) $(SIM) host/test_bridge.c -o $@

$(BUILD)/host/bridge_stream: $(CORE) $(SIM) host/bridge_stream.c $(CORE_H) $(SIM_H)
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) $(CORE) $(SIM) host/bridge_stream.c -o $@

# the simulated CRM100 alone, for the Python spidev transport's tests (ctypes)
$(BUILD)/host/libcrm100_sim.so: host/sim_crm100.c host/sim_crm100.h core/crm100_protocol.h
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -fPIC -shared host/sim_crm100.c -o $@

cross: $(BUILD)/arm/crm100_bridge.elf
	$(CROSS)size $<
	@$(CROSS)size $< | awk 'NR == 2 { printf "flash: %d bytes (text + data)  RAM: %d bytes (data + bss, of which 1024 reserved for the stack)\n", $$1 + $$2, $$2 + $$3 }'
	python3 tools/cpu_estimate.py --objdump $(CROSS)objdump --elf $< --rate-hz $(RATE_HZ)

$(BUILD)/arm/crm100_bridge.elf: $(CORE) $(BOARD) $(CORE_H) board/nucleo_f446re/stm32f446re.ld
	@mkdir -p $(@D)
	$(CROSS)gcc $(ARM_CFLAGS) $(CORE) $(BOARD) $(ARM_LDFLAGS) -o $@
	$(CROSS)objcopy -O binary $@ $(BUILD)/arm/crm100_bridge.bin
	$(CROSS)objcopy -O ihex $@ $(BUILD)/arm/crm100_bridge.hex

clean:
	rm -rf $(BUILD)
