apiVersion: apps/v1
kind: Deployment
metadata:
  name: tracking
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
spec:
  replicas: 2
  strategy: {type: RollingUpdate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
    spec:
      # replicas spread over the machines; they share the demos through the bus (each demo is claimed once)
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
      containers:
        - name: tracking
          image: bikvil/tracking:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["python", "-m", "bikvil_tracking"]
          env:
            - {name: BIKVIL_SERVICE, value: tracking}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tcp/bikvil-router.bikvil.svc.cluster.local:7447"}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: scratch, mountPath: /data}
      volumes:
        - name: scratch
          emptyDir: {}
